"""Scene loading: built-ins, Mitsuba XML files, sensors -> observers, error messages."""

import math
import re

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from mvpt.errors import MvptError
from mvpt.scene.builtin import CORNELL_CAMERA
from mvpt.scene.loader import load_scene

EMITTER = '<shape type="rectangle"><emitter type="area"/></shape>'


def perspective(
    attrs: str = "",
    fov_axis: str = "x",
    fov: float = 45.0,
    w: int = 64,
    h: int = 48,
    extra: str = "",
):
    return f"""
    <sensor type="perspective" {attrs}>
      <float name="fov" value="{fov}"/>
      <string name="fov_axis" value="{fov_axis}"/>
      <transform name="to_world">
        <lookat origin="1, 2, 3" target="0, 0, 0" up="0, 1, 0"/>
      </transform>
      {extra}
      <film type="hdrfilm">
        <integer name="width" value="{w}"/><integer name="height" value="{h}"/>
      </film>
    </sensor>"""


THINLENS = """
    <sensor type="thinlens" id="lens">
      <float name="fov" value="30"/>
      <string name="fov_axis" value="smaller"/>
      <float name="aperture_radius" value="0.05"/>
      <float name="focus_distance" value="2.5"/>
      <float name="near_clip" value="0.1"/>
      <float name="shutter_open" value="0.25"/>
      <float name="shutter_close" value="0.75"/>
      <transform name="to_world">
        <lookat origin="-2, 1, 4" target="0.5, 0, 0" up="0, 1, 0.2"/>
      </transform>
      <film type="hdrfilm">
        <integer name="width" value="72"/><integer name="height" value="40"/>
      </film>
    </sensor>"""


def write_xml(tmp_path, body: str, name: str = "scene.xml"):
    path = tmp_path / name
    path.write_text(f'<scene version="3.0.0">\n{body}\n</scene>\n')
    return path


def ray_dir(sensor, x: float, y: float) -> np.ndarray:
    ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(x, y), mi.Point2f(0.5, 0.5))
    return np.array([dr.ravel(c)[0] for c in (ray.d.x, ray.d.y, ray.d.z)], dtype=np.float64)


def test_builtin():
    loaded = load_scene("cornell-box")
    assert loaded.name == "cornell-box" and loaded.source == "builtin:cornell-box"
    assert loaded.cameras == [CORNELL_CAMERA]
    assert isinstance(loaded.scene_dict, dict) and len(loaded.scene.shapes()) > 0


def test_unknown_builtin():
    with pytest.raises(MvptError, match="unknown scene 'nope'"):
        load_scene("nope")


def test_builtin_with_params():
    with pytest.raises(MvptError) as e:
        load_scene("cornell-box", {"res": "32"})
    assert e.value.key == "params"


def test_xml_one_camera(tmp_path):
    path = write_xml(tmp_path, perspective() + EMITTER)
    loaded = load_scene(str(path))
    assert loaded.name == "scene" and loaded.source == str(path.resolve())
    assert loaded.scene_dict is None
    (cam,) = loaded.cameras
    assert (cam.name, cam.width, cam.height, cam.aperture_radius) == ("sensor0", 64, 48, 0.0)
    assert cam.fov == pytest.approx(45.0, abs=1e-4)
    assert np.allclose(cam.origin, (1, 2, 3)) and cam.validate() is cam


def test_two_sensors_and_names(tmp_path):
    # Identical sensors: Mitsuba's optimize pass would merge them into one object.
    body = perspective('id="main cam"') + perspective() + perspective('id="b"', fov=30) + EMITTER
    cams = load_scene(str(write_xml(tmp_path, body))).cameras
    names = [c.name for c in cams]
    assert names == ["main_cam", "sensor1", "b"]
    assert cams[2].fov == pytest.approx(30.0, abs=1e-4)
    assert all(re.fullmatch(r"[A-Za-z0-9_.-]+", n) for n in names)


def test_no_sensor(tmp_path):
    assert load_scene(str(write_xml(tmp_path, EMITTER))).cameras == []


def test_thinlens_values(tmp_path):
    (cam,) = load_scene(str(write_xml(tmp_path, THINLENS + EMITTER))).cameras
    assert cam.name == "lens" and (cam.width, cam.height) == (72, 40)
    assert cam.fov > 40  # fov_axis "smaller" is y here: 30 degrees vertically
    assert (cam.aperture_radius, cam.focus_distance, cam.near_clip) == (0.05, 2.5, 0.1)
    assert (cam.t0, cam.t1) == (0.25, 0.75)


@pytest.mark.parametrize(
    "body", [perspective(fov_axis="y", w=64, h=40), THINLENS], ids=["perspective", "thinlens"]
)
def test_observer_reproduces_sensor(tmp_path, body):
    """Same basis and horizontal fov as Mitsuba's own rays through the film."""
    loaded = load_scene(str(write_xml(tmp_path, body + EMITTER)))
    sensor, cam = loaded.scene.sensors()[0], loaded.cameras[0]
    right, up, forward = cam.basis()
    assert np.allclose(ray_dir(sensor, 0.5, 0.5), forward, atol=1e-5)
    left_edge, top_edge = ray_dir(sensor, 0.0, 0.5), ray_dir(sensor, 0.5, 0.0)
    assert math.degrees(math.acos(np.dot(left_edge, forward))) == pytest.approx(
        cam.fov / 2, abs=1e-3
    )
    assert np.dot(left_edge, right) < 0 and abs(np.dot(left_edge, up)) < 1e-5
    assert np.dot(top_edge, up) > 0 and abs(np.dot(top_edge, right)) < 1e-5
    # Vertical fov follows from the aspect ratio, so the film's aspect is carried too.
    tan_half_y = math.tan(math.radians(cam.fov / 2)) * cam.height / cam.width
    assert math.atan(tan_half_y) == pytest.approx(math.acos(np.dot(top_edge, forward)), abs=1e-5)


def test_principal_point_offsets_are_read(tmp_path):
    """An XML sensor's principal_point_offset_x/y: our rays through the film are its rays."""
    from mvpt.camera import CameraArray

    extra = (
        '<float name="principal_point_offset_x" value="0.12"/>'
        '<float name="principal_point_offset_y" value="-0.2"/>'
    )
    loaded = load_scene(str(write_xml(tmp_path, perspective(extra=extra) + EMITTER)))
    sensor, cam = loaded.scene.sensors()[0], loaded.cameras[0]
    assert cam.principal_point == pytest.approx(((0.5 - 0.12) * 64, (0.5 + 0.2) * 48))
    uv = np.random.default_rng(3).random((100, 2))
    film = mi.Point2f(uv[:, 0] * cam.width, uv[:, 1] * cam.height)
    ours = CameraArray([cam]).sample_ray(mi.UInt32(0), film, mi.Point2f(0.5))
    ref, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(uv[:, 0], uv[:, 1]), mi.Point2f(0.5))
    assert np.abs(np.array(ours.d) - np.array(ref.d)).max() < 1e-5
    # Zero offsets (as exporters write them): a centred camera.
    zero = '<float name="principal_point_offset_x" value="0"/>'
    (cam,) = load_scene(str(write_xml(tmp_path, perspective(extra=zero) + EMITTER))).cameras
    assert cam.principal_point is None


def test_params_substitution(tmp_path):
    body = '<default name="res" value="32"/>' + perspective(w="$res", h="$res") + EMITTER
    path = write_xml(tmp_path, body)
    assert load_scene(str(path)).cameras[0].width == 32
    cam = load_scene(str(path), {"res": "20"}).cameras[0]
    assert (cam.width, cam.height) == (20, 20)


def test_unset_param(tmp_path):
    path = write_xml(tmp_path, perspective(w="$res") + EMITTER)
    with pytest.raises(MvptError, match=r"\$res is not set; pass it with -D res=VALUE") as e:
        load_scene(str(path))
    line = next(i for i, t in enumerate(path.read_text().splitlines(), 1) if "$res" in t)
    assert e.value.source == f"{path.resolve()}:{line}"


def test_missing_file(tmp_path):
    with pytest.raises(MvptError, match="no such file: .*missing.xml"):
        load_scene(str(tmp_path / "missing.xml"))


def test_not_xml(tmp_path):
    path = tmp_path / "scene.obj"
    path.write_text("v 0 0 0\n")
    with pytest.raises(MvptError, match=r"is not a scene file mvpt reads"):
        load_scene(str(path))


def test_malformed_xml(tmp_path):
    path = write_xml(tmp_path, '<shape type="rectangle">\n<emitter type="area">\n</shape>')
    with pytest.raises(MvptError) as e:
        load_scene(str(path))
    msg = str(e.value)
    assert msg.startswith(f"{path.resolve()}:") and re.match(
        r"\d+$", e.value.source.rsplit(":", 1)[1]
    )
    assert "XML parse error" in msg and "[parser.cpp" not in msg and "\n" not in msg


@pytest.mark.parametrize("kind", ["ply", "obj"])
def test_missing_mesh(tmp_path, kind):
    rel = f"meshes/nope.{kind}"
    path = write_xml(
        tmp_path, f'<shape type="{kind}"><string name="filename" value="{rel}"/></shape>'
    )
    with pytest.raises(MvptError) as e:
        load_scene(str(path))
    msg = str(e.value)
    assert e.value.source == f"{path.resolve()}:2"
    assert f"needs file '{rel}', which does not exist" in msg and str(tmp_path / rel) in msg
    assert "relative paths resolve from the XML file's folder" in msg and "[" not in msg


def test_relative_mesh_from_xml_folder(tmp_path, monkeypatch):
    (tmp_path / "scene").mkdir()
    (tmp_path / "scene" / "tri.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    path = write_xml(
        tmp_path / "scene", '<shape type="obj"><string name="filename" value="tri.obj"/></shape>'
    )
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    loaded = load_scene(str(path))
    assert len(loaded.scene.shapes()) == 1
    assert mi.file_resolver().resolve("tri.obj") == mi.filesystem.path(
        "tri.obj"
    )  # resolver left as it was


def test_unsupported_sensor(tmp_path):
    path = write_xml(tmp_path, '<sensor type="orthographic" id="ortho"/>')
    with pytest.raises(
        MvptError, match=r"sensor 'ortho' \(Mitsuba OrthographicCamera\) is not supported"
    ):
        load_scene(str(path))


# -- films: filters, crop windows, what is not used ------------------------------


def _film(inner: str, w: int = 32, h: int = 24) -> str:
    return f"""
    <sensor type="perspective" id="cam">
      <transform name="to_world">
        <lookat origin="1, 2, 3" target="0, 0, 0" up="0, 1, 0"/>
      </transform>
      <film type="hdrfilm">
        <integer name="width" value="{w}"/><integer name="height" value="{h}"/>
        {inner}
      </film>
    </sensor>"""


@pytest.mark.parametrize(
    ("rfilter", "expected"),
    [
        ("", ("gaussian", 0.5, False)),  # Mitsuba's default
        ('<rfilter type="box"/>', ("box", 0.5, False)),
        ('<rfilter type="tent"/>', ("tent", 0.5, False)),
        ('<rfilter type="gaussian"><float name="stddev" value="0.3"/></rfilter>'
         '<boolean name="sample_border" value="true"/>', ("gaussian", 0.3, True)),
    ],
    ids=["default", "box", "tent", "gaussian-0.3"],
)  # fmt: skip
def test_film_filters_are_read(tmp_path, rfilter, expected):
    loaded = load_scene(str(write_xml(tmp_path, _film(rfilter) + EMITTER)))
    (cam,) = loaded.cameras
    assert (cam.pixel_filter, cam.filter_stddev, cam.sample_border) == expected
    assert loaded.fallbacks == []


def test_filters_mvpt_lacks_become_the_tent_said_once(tmp_path):
    loaded = load_scene(str(write_xml(tmp_path, _film('<rfilter type="mitchell"/>') + EMITTER)))
    assert loaded.cameras[0].pixel_filter == "tent"
    assert loaded.fallbacks == [
        "sensor 'cam': film filter MitchellNetravali is not available; "
        "using tent (the nearest of box, tent, gaussian)"
    ]


def test_crop_window_is_an_off_axis_view(tmp_path):
    """A crop window's pixels are those of the full film: our rays through the
    window's film points are Mitsuba's (with a principal point offset too)."""
    from mvpt.camera import CameraArray

    crop = (
        '<integer name="crop_offset_x" value="5"/><integer name="crop_offset_y" value="3"/>'
        '<integer name="crop_width" value="12"/><integer name="crop_height" value="16"/>'
    )
    extra = '<float name="principal_point_offset_x" value="0.1"/>'
    body = perspective(w=40, h=30, extra=extra).replace("</film>", crop + "</film>")
    loaded = load_scene(str(write_xml(tmp_path, body + EMITTER)))
    sensor, cam = loaded.scene.sensors()[0], loaded.cameras[0]
    assert (cam.width, cam.height) == (12, 16) and cam.principal_point is not None
    uv = np.random.default_rng(5).random((200, 2))
    film = mi.Point2f(uv[:, 0] * cam.width, uv[:, 1] * cam.height)
    ours = CameraArray([cam]).sample_ray(mi.UInt32(0), film, mi.Point2f(0.5))
    ref, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(uv[:, 0], uv[:, 1]), mi.Point2f(0.5))
    assert np.abs(np.array(ours.d) - np.array(ref.d)).max() < 1e-5


def test_what_is_not_used_is_listed_once(tmp_path):
    body = f"""
    <integrator type="volpath"><integer name="max_depth" value="7"/></integrator>
    <medium type="homogeneous" id="fog"/>
    <sensor type="orthographic" id="ortho"/>
    {_film('<string name="pixel_format" value="rgba"/>')}
    <shape type="sphere" id="ball"><ref name="interior" id="fog"/><bsdf type="null"/></shape>
    {EMITTER}"""
    body = body.replace(
        '<film type="hdrfilm">',
        '<float name="far_clip" value="50"/><sampler type="multijitter">'
        '<integer name="sample_count" value="64"/></sampler><film type="hdrfilm">',
    )
    loaded = load_scene(str(write_xml(tmp_path, body)))
    assert [c.name for c in loaded.cameras] == ["cam"]  # the orthographic one left out
    lines = loaded.fallbacks
    assert len(lines) == len(set(lines)) == 6, lines
    for words in (
        ("'cam'", "pixel_format rgba", "not used", "--rgba"),
        ("'cam'", "far_clip 50"),
        ("'cam'", "sampler multijitter (64 spp)", "--spp"),
        ("'ortho'", "OrthographicCamera", "not used"),
        ("integrator VolumetricPathIntegrator, max_depth 7", "--max-depth"),
        ("medium 'fog'", "'ball'", "surfaces only"),
    ):
        assert sum(all(w in line for w in words) for line in lines) == 1, (words, lines)


# -- malformed and truncated files: one line, naming the file ---------------------


@pytest.mark.parametrize(
    ("cut", "words"),
    [
        (90, ("ends there (truncated?)",)),  # inside an attribute: a byte offset
        (-10, ("ends there (truncated?)",)),  # before the closing tag
        (0, ("the file is empty",)),
    ],
    ids=["in-attribute", "before-closing-tag", "empty"],
)
def test_truncated_xml_is_one_line(tmp_path, cut, words):
    text = write_xml(tmp_path, perspective() + EMITTER).read_text()
    path = tmp_path / "cut.xml"
    path.write_text(text[:cut] if cut >= 0 else text[: text.rindex("</scene>") + cut])
    with pytest.raises(MvptError) as e:
        load_scene(str(path))
    msg = str(e.value)
    assert msg.startswith(f"{path.resolve()}:") and "\n" not in msg and "[parser" not in msg
    assert "XML parse error" in msg and all(w in msg for w in words), msg


def test_truncated_mesh_is_one_line(tmp_path):
    """A PLY file cut short: one line naming the XML line and the mesh, not 'missing'
    (Mitsuba's reader reports a stale 'No such file or directory')."""
    (tmp_path / "tri.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    ply = tmp_path / "tri.ply"
    mi.load_dict({"type": "obj", "filename": str(tmp_path / "tri.obj")}).write_ply(str(ply))
    data = ply.read_bytes()
    for size, name in ((len(data) - 8, "body"), (40, "header")):
        (tmp_path / f"cut-{name}.ply").write_bytes(data[:size])
        path = write_xml(
            tmp_path, f'<shape type="ply"><string name="filename" value="cut-{name}.ply"/></shape>'
        )
        with pytest.raises(MvptError) as e:
            load_scene(str(path))
        msg = str(e.value)
        assert e.value.source == f"{path.resolve()}:2" and "\n" not in msg, msg
        assert "could not read its file (truncated or malformed?)" in msg, msg
        assert "does not exist" not in msg


def test_an_exr_loads_with_one_thread(tmp_path):
    """Mitsuba's OpenEXR reader waits forever with one Dr.Jit thread (an environment
    map at --threads 1, or in a 1-thread worker): load_scene raises the count while
    it loads.  In a subprocess, so that a hang fails the test instead of the suite."""
    import subprocess
    import sys
    import textwrap

    xml = tmp_path / "env.xml"
    xml.write_text(
        '<scene version="3.0.0"><emitter type="envmap">'
        '<string name="filename" value="env.exr"/></emitter></scene>'
    )
    code = textwrap.dedent(f"""
        import numpy as np
        import mvpt.backend
        mvpt.backend.set_backend("llvm")
        import drjit as dr
        from mvpt.io.exr import write_exr
        from mvpt.scene.loader import load_scene
        write_exr({str(tmp_path / "env.exr")!r}, np.ones((8, 16, 3), np.float32))
        dr.set_thread_count(1)
        load_scene({str(xml)!r})
        print("threads", dr.thread_count())
    """)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "threads 1" in done.stdout
