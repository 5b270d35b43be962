"""USD files that are wrong (one error line) and prims mvpt cannot map (said once,
the render goes on)."""

from __future__ import annotations

import numpy as np
import pytest
import usd_stages as us
from pxr import Sdf, UsdGeom, UsdShade

import mvpt
from mvpt.errors import MvptError
from mvpt.scene.loader import load_scene
from mvpt.scene.usd import load_usd


def _error(path) -> str:
    with pytest.raises(MvptError) as info:
        load_scene(str(path))
    text = str(info.value)
    assert "\n" not in text and "pxrInternal" not in text and "Traceback" not in text
    return text


def _good_stage(tmp_path, suffix=".usda"):
    path = tmp_path / f"good{suffix}"
    stage = us.new_stage(path)
    us.cube(stage, "/World/Box")
    us.light(stage, "DomeLight", "/World/Sky")
    us.camera(stage, "/World/Cam")
    stage.GetRootLayer().Save()
    return path


def test_truncated_and_malformed_files(tmp_path):
    text = _good_stage(tmp_path).read_text()
    cut = tmp_path / "cut.usda"
    cut.write_text(text[: text.index("def Camera")])
    assert _error(cut).startswith(f"{cut}:")  # FILE:LINE: what is wrong
    bad = tmp_path / "bad.usda"
    bad.write_text('#usda 1.0\ndef Xform "World" {\n    double3 xformOp:translate = (1, 2\n}\n')
    assert _error(bad) == (
        f"{bad}:4: USD parse error: expected ')' at '}}' in </World.xformOp:translate> (column 1)"
    )
    crate = _good_stage(tmp_path, ".usdc").read_bytes()
    half = tmp_path / "half.usdc"
    half.write_bytes(crate[: len(crate) // 2])
    assert "truncated" in _error(half) and str(half) in _error(half)
    junk = tmp_path / "junk.usdz"
    junk.write_bytes(b"not a zip archive " * 8)
    assert _error(junk).startswith(f"{junk}: cannot read the file as a USD layer")
    empty = tmp_path / "empty.usd"
    empty.write_text("")
    assert _error(empty) == f"{empty}: the file is empty; it is no USD layer"


def test_missing_files(tmp_path):
    ref = tmp_path / "shot.usda"
    ref.write_text(
        '#usda 1.0\ndef Xform "World" {\n'
        '    def Xform "Chair" (references = @props/chair.usda@</Chair>) {}\n}\n'
    )
    assert _error(ref) == (
        f"{ref}: the reference of prim </World/Chair> names @props/chair.usda@, which does "
        "not exist (relative paths resolve from the folder of shot.usda)"
    )
    sub = tmp_path / "sub.usda"
    sub.write_text("#usda 1.0\n(\n    subLayers = [@layout.usda@]\n)\n")
    assert "sublayer @layout.usda@ does not exist" in _error(sub)
    tex = tmp_path / "tex.usda"
    stage = us.new_stage(tex)
    box = us.cube(stage, "/World/Box")
    material, shader = us.preview_material(stage, "/World/Looks/M")
    us.connect(
        shader, "diffuseColor", us.texture(stage, "/World/Looks/M/Tex", "maps/wood.png"), "rgb"
    )
    us.bind(box, material)
    stage.GetRootLayer().Save()
    assert _error(tex) == (
        f"{tex}: texture @maps/wood.png@ of </World/Looks/M/Tex> does not exist (relative "
        "paths resolve from the folder of the layer that names it)"
    )
    assert _error(tmp_path / "nowhere.usd") == f"scene: no such file: {tmp_path / 'nowhere.usd'}"


def test_malformed_mesh_names_the_prim(tmp_path):
    path = tmp_path / "mesh.usda"
    stage = us.new_stage(path)
    us.mesh(stage, "/World/Tri", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [[0, 1, 5]])
    stage.GetRootLayer().Save()
    assert _error(path) == (
        f"{path}: mesh </World/Tri>: faceVertexIndices refer to point 5 but the mesh has 3 points"
    )


def test_unmappable_prims_are_said_once_and_the_render_goes_on(tmp_path, capsys):
    path = tmp_path / "odd.usda"
    stage = us.new_stage(path)
    us.cube(stage, "/World/Box")
    stage.DefinePrim("/World/Smoke", "Volume")
    stage.DefinePrim("/World/Hair", "BasisCurves")
    stage.DefinePrim("/World/Thing", "MyStudioWidget")
    stage.DefinePrim("/World/Trees", "PointInstancer")
    stage.DefinePrim("/World/Guide", "Mesh")
    UsdGeom.Imageable(stage.GetPrimAtPath("/World/Guide")).CreatePurposeAttr("guide")
    hidden = us.cube(stage, "/World/Hidden")
    hidden.CreateVisibilityAttr("invisible")
    # A MaterialX network (no UsdPreviewSurface) on a second box.
    other = us.cube(stage, "/World/Other")
    us.place(other, translate=(2.0, 0.0, 0.0))
    mtlx = UsdShade.Material.Define(stage, "/World/Looks/Mx")
    std = UsdShade.Shader.Define(stage, "/World/Looks/Mx/Std")
    std.CreateIdAttr("ND_standard_surface_surfaceshader")
    std.CreateOutput("out", Sdf.ValueTypeNames.Token)
    mtlx.CreateSurfaceOutput("mtlx").ConnectToSource(std.ConnectableAPI(), "out")
    us.bind(other, mtlx)
    us.light(stage, "RectLight", "/World/Lamp", intensity=5.0)
    us.light(stage, "DistantLight", "/World/Sun", intensity=2.0, angle=0.0)
    us.camera(stage, "/World/Cam", translate=(1.0, 0.0, 6.0))
    stage.GetRootLayer().Save()

    loaded = load_scene(str(path))
    assert loaded.fallbacks == [
        "/World/Smoke: prim type 'Volume' is not mapped: left out",
        "/World/Hair: prim type 'BasisCurves' is not mapped: left out",
        "/World/Thing: prim type 'MyStudioWidget' is not mapped: left out",
        "/World/Trees: PointInstancer is not mapped: left out",
        "/World/Looks/Mx: shader network not mapped (ND_standard_surface_surfaceshader): "
        "diffuse displayColor or 0.18 grey",
    ]
    summary = load_usd(path)  # what mvpt inspect shows
    assert summary.materials == [
        "/World/Looks/Mx: ND_standard_surface_surfaceshader: not mapped, diffuse"
    ]
    assert summary.lights == [
        "RectLight /World/Lamp: rectangle area light, radiance (5, 5, 5)",
        "DistantLight /World/Sun: directional along (0, 0, -1), irradiance (2, 2, 2)",
    ]
    ids = sorted(s.id() for s in loaded.scene.shapes())
    assert ids == ["World-Box", "World-Lamp", "World-Other"]  # no guide, nothing hidden
    job = mvpt.Job(scene=str(path), resolution=(8, 8))
    job.settings.spp = 2
    result = mvpt.render(job, progress=False)
    assert np.isfinite(result.images["Cam"]).all()
    err = capsys.readouterr().err
    for line in loaded.fallbacks:
        assert err.count(f"mvpt: warning: {line}") == 1


def test_job_file_scene_path_is_relative_to_the_job(tmp_path):
    from mvpt.job import load_job

    _good_stage(tmp_path)
    (tmp_path / "job.toml").write_text('scene = "good.usda"\n')
    job = load_job(tmp_path / "job.toml")
    assert job.scene == str(tmp_path / "good.usda") and job.scene_stem == "good"
    job.validate()
