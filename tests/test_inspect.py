"""``mvpt inspect``: what a scene would render, from any LoadedScene (no rendering)."""

import json

import mitsuba as mi
import numpy as np
from typer.testing import CliRunner

from mvpt.cli import app
from mvpt.scene.animation import Animation, CameraTrack, MatrixTrack
from mvpt.scene.inspect import format_summary, summary
from mvpt.scene.loader import LoadedScene, load_scene

SCENE = """<scene version="3.0.0">
  <integrator type="path"><integer name="max_depth" value="5"/></integrator>
  <sensor type="thinlens" id="lens">
    <float name="fov" value="50"/>
    <float name="aperture_radius" value="0.05"/><float name="focus_distance" value="3"/>
    <float name="shutter_open" value="0.1"/><float name="shutter_close" value="0.6"/>
    <transform name="to_world"><lookat origin="0, 1, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm">
      <integer name="width" value="40"/><integer name="height" value="20"/>
      <rfilter type="gaussian"><float name="stddev" value="0.4"/></rfilter>
    </film>
  </sensor>
  <bsdf type="diffuse" id="grey"/>
  <shape type="cube" id="box-a"><ref id="grey"/></shape>
  <shape type="cube" id="box-b"><ref id="grey"/></shape>
  <shape type="sphere" id="ball"><bsdf type="roughconductor" id="metal"/></shape>
  <shape type="rectangle" id="lamp"><emitter type="area" id="lamp-light"/></shape>
  <emitter type="point" id="bulb"><point name="position" x="0" y="2" z="0"/></emitter>
  <emitter type="constant"/>
</scene>
"""


def _xml(tmp_path):
    path = tmp_path / "room.xml"
    path.write_text(SCENE)
    return path


def test_summary_of_an_xml_scene(tmp_path):
    s = summary(load_scene(str(_xml(tmp_path))))
    (cam,) = s["cameras"]
    assert cam["name"] == "lens" and cam["type"] == "thinlens" and cam["resolution"] == [40, 20]
    assert cam["lens"] == {"aperture_radius": 0.05, "focus_distance": 3.0}
    assert cam["shutter"] == [0.1, 0.6] and cam["fov"] == 50.0
    assert cam["pixel_filter"] == {"type": "gaussian", "stddev": 0.4, "sample_border": False}
    lights = {(light["type"], light["id"], light.get("shape")) for light in s["lights"]}
    assert lights == {
        ("area", "lamp-light", "lamp"),
        ("point", "bulb", None),
        ("constant", None, None),
    }
    by_id = {m["id"]: m for m in s["materials"] if m["id"]}
    # (Mitsuba's loader merges the two cubes of one BSDF into one mesh.)
    assert by_id["grey"]["type"] == "diffuse" and by_id["grey"]["triangles"] == 24
    assert by_id["metal"]["type"] == "roughconductor" and by_id["metal"]["shapes"] == ["ball"]
    assert s["shapes"]["triangles"] == 26 and s["shapes"]["analytic"] == 1
    assert s["animation"] == {"names": [], "tracks": [], "camera": None, "time_range": None}
    assert (
        len(s["fallbacks"]) == 1 and "integrator PathIntegrator, max_depth 5" in s["fallbacks"][0]
    )
    text = format_summary(s)
    for line in (
        "lens: thinlens 40x20, fov 50 x",
        "gaussian filter (stddev 0.4), cut at the film's edge",
        "area 'lamp-light' on shape 'lamp'",
        "diffuse 'grey': 1 shape, 24 triangles",
        "fallbacks (1):",
        "animation: none (static)",
    ):
        assert line in text, (line, text)


def test_summary_of_a_builtin_animation():
    s = summary(load_scene("cornell-moving-cubes"))
    assert {t["id"] for t in s["animation"]["tracks"]} == {"cube-rotating", "cube-translating"}
    assert s["animation"]["time_range"] == [0.0, 1.0]
    assert "time range: [0, 1]" in format_summary(s)


def test_summary_takes_what_an_importer_said():
    """Any LoadedScene (glTF, USD): the importer's notes on lights and materials,
    its animation names, imported tracks and time range, its fallbacks."""
    scene = mi.load_dict({"type": "scene", "mesh": {"type": "cube"}})
    cam = load_scene("cornell-box").cameras[0]
    animation = Animation(
        imported=(MatrixTrack("mesh", lambda t: np.eye(4), np.eye(4), (0.0, 2.0)),),
        camera=CameraTrack(lambda t: ((0, 0, 4), (0, 0, 0), (0, 1, 0), None), (0.0, 1.0, 2.0)),
    )
    loaded = LoadedScene(
        "imported", "/x/scene.gltf", scene, [cam], animation=animation,
        fallbacks=["/Scene/Smoke: a volume is not rendered; surfaces only"],
        animations=("Walk", "Run"), time_range=(0.0, 2.0),
        lights=["point 'Lamp' at (0, 2, 0), 1.2 W/sr"], materials=["Wood: principled"],
    )  # fmt: skip
    s = summary(loaded)
    assert s["animation"]["names"] == ["Walk", "Run"] and s["animation"]["time_range"] == [0, 2]
    assert s["animation"]["tracks"] == [{"kind": "matrix", "id": "mesh", "keys": 2}]
    assert s["animation"]["camera"] == {"keys": 3}
    text = format_summary(s)
    for line in ("point 'Lamp' at (0, 2, 0)", "Wood: principled", "animations: Walk, Run",
                 "camera: 3 keys", "/Scene/Smoke: a volume"):  # fmt: skip
        assert line in text, (line, text)


def test_cli_inspect(tmp_path):
    runner = CliRunner()
    path = _xml(tmp_path)
    result = runner.invoke(app, ["inspect", str(path)], prog_name="mvpt")
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith(f"scene: room ({path.resolve()})")
    result = runner.invoke(app, ["inspect", str(path), "--json"], prog_name="mvpt")
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout) == summary(load_scene(str(path)))
    # A truncated file: one line naming the file.
    cut = tmp_path / "cut.xml"
    cut.write_text(SCENE[: SCENE.index("<shape")] + '<shape type="cu')
    result = runner.invoke(app, ["inspect", str(cut)], prog_name="mvpt")
    assert result.exit_code == 2 and "Traceback" not in result.output
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith(f"mvpt: error: {cut.resolve()}:") and "truncated?" in line, line


def test_inspect_a_gltf_file(tmp_path):
    """The same summary for a glTF file (mvpt.scene.gltf): its camera, the punctual
    light the importer describes, the animation by name and its time range."""
    from gltf_build import GltfBuilder, box

    b = GltfBuilder()
    p, n, i = box((0.6, 0.6, 0.6))
    white = b.material(name="white", pbrMetallicRoughness={"baseColorFactor": [0.8] * 3 + [1]})
    nodes = [
        b.node(name="box", mesh=b.mesh(p, i, n, material=white)),
        b.node(name="cam", camera=b.camera(0.8), translation=[0, 0.3, 3]),
        b.node(
            name="bulb", translation=[0, 2, 0], extensions={"KHR_lights_punctual": {"light": 0}}
        ),
    ]
    b.light(type="point", intensity=10.0)
    b.animation([(0, "translation", [0, 2], [[0, 0, 0], [0.5, 0, 0]], "LINEAR")], "slide")
    b.scene(nodes)
    path = b.save(tmp_path / "shot.glb")
    result = CliRunner().invoke(app, ["inspect", str(path), "--json"], prog_name="mvpt")
    assert result.exit_code == 0, result.output
    s = json.loads(result.stdout)
    assert [c["name"] for c in s["cameras"]] == ["cam"]
    assert s["cameras"][0]["pixel_filter"] == {"type": "box"}
    assert any(light["type"] == "point" for light in s["lights"]) and s["light_notes"]
    assert s["animation"]["names"] == ["slide"] and s["animation"]["time_range"] == [0.0, 2.0]
    assert s["animation"]["tracks"] and s["materials"]
    assert "animations: slide" in format_summary(s)
