"""USD stages (mvpt.scene.usd): meshes, preview surfaces, lights, cameras, animation.

Stages are made here with pxr.  The renders compare a stage with the Mitsuba
scene dict written by hand from the same numbers (means within the standard
error of independent runs), and a time-sampled motion with the job file's
track of the same motion (equal images for one seed).
"""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest
import usd_stages as us
from mcstats import block_means, chi2_limit, chi2_per_dof, zscores
from pxr import Gf, Sdf, UsdGeom, UsdLux

import mvpt
from mvpt.integrators import render_job
from mvpt.job import RenderSettings
from mvpt.observers import Observer
from mvpt.scene.animation import Animation, Keyframe, Track
from mvpt.scene.loader import ImportOptions, load_scene

T = mi.ScalarTransform4f
RUNS = 8


def _box_scene(tmp_path, normalize=True):
    """A box under a transformed group on a floor, a rect light, an emissive panel
    and a camera; returns the stage's path."""
    path = tmp_path / "box.usda"
    stage = us.new_stage(path)
    group = UsdGeom.Xform.Define(stage, "/World/Group")
    us.place(group, translate=(0.1, 0.0, -0.2), rotate=(0.0, 30.0, 0.0), scale=(1.2, 1.2, 1.2))
    box = us.cube(stage, "/World/Group/Box")
    us.place(box, translate=(0.0, 0.5, 0.0))
    red, _ = us.preview_material(
        stage, "/World/Looks/Box", diffuseColor=(0.7, 0.5, 0.3), roughness=0.6
    )
    us.bind(box, red)
    floor = us.mesh(
        stage, "/World/Floor", [(-2, 0, 2), (2, 0, 2), (2, 0, -2), (-2, 0, -2)], [[0, 1, 2, 3]]
    )
    floor.CreateDisplayColorAttr([(0.4, 0.6, 0.4)])
    panel = us.mesh(
        stage,
        "/World/Panel",
        [(-1.5, 0.2, 0.3), (-1.5, 0.2, -0.3), (-1.5, 0.8, -0.3), (-1.5, 0.8, 0.3)],
        [[0, 1, 2, 3]],
    )
    glow, _ = us.preview_material(
        stage, "/World/Looks/Glow", diffuseColor=(0.0, 0.0, 0.0), emissiveColor=(2.0, 1.0, 0.5)
    )
    us.bind(panel, glow)
    light = us.rect_light(
        stage, "/World/Light", 1.0, 0.5, intensity=4.0, exposure=1.0, normalize=normalize
    )
    us.place(light, translate=(0.0, 2.0, 0.0), rotate=(-90.0, 0.0, 0.0))
    us.camera(
        stage,
        "/World/Cam",
        translate=(0.0, 1.5, 4.0),
        rotate=(-20.0, 0.0, 0.0),
        focalLength=30.0,
        horizontalAperture=36.0,
        verticalAperture=24.0,
        fStop=8.0,
        focusDistance=3.5,
    )
    stage.GetRootLayer().Save()
    return path


def _box_dict() -> tuple[dict, Observer]:
    """The same scene written for Mitsuba by hand, and its camera."""
    group = T().translate([0.1, 0.0, -0.2]).rotate([0, 1, 0], 30.0).scale(1.2)
    black = {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0, 0, 0]}}
    scene = {
        "type": "scene",
        "box": {
            "type": "cube",
            "to_world": group @ T().translate([0, 0.5, 0]).scale(0.5),
            "bsdf": {
                "type": "principled",
                "base_color": {"type": "rgb", "value": [0.7, 0.5, 0.3]},
                "roughness": 0.6,
                "eta": 1.5,
            },
        },
        "floor": {
            "type": "rectangle",
            "to_world": T().rotate([1, 0, 0], -90.0).scale(2.0),
            "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.4, 0.6, 0.4]}},
        },
        "panel": {
            "type": "rectangle",
            "to_world": T().translate([-1.5, 0.5, 0.0]).rotate([0, 1, 0], 90.0).scale(0.3),
            "bsdf": {"type": "principled", "base_color": {"type": "rgb", "value": [0, 0, 0]}},
            "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [2.0, 1.0, 0.5]}},
        },
        # 4 * 2^1 / (1 x 0.5): normalize divides by the area.
        "light": {
            "type": "rectangle",
            "to_world": T().translate([0, 2, 0]).rotate([1, 0, 0], 90.0).scale([0.5, 0.25, 1.0]),
            "bsdf": black,
            "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [16.0] * 3}},
        },
    }
    a = math.radians(-20.0)
    forward = (0.0, -math.sin(-a), -math.cos(a))  # R_x(-20) (0, 0, -1)
    up = (0.0, math.cos(a), math.sin(a))
    fov = math.degrees(2 * math.atan(36.0 / (2 * 30.0)))
    # A thin lens: focal length 30 tenths of a unit = 3 units, f/8.
    cam = Observer(
        name="Cam",
        origin=(0.0, 1.5, 4.0),
        target=tuple(np.add((0.0, 1.5, 4.0), forward)),
        up=up,
        fov=fov,
        width=24,
        height=16,
        aperture_radius=3.0 / (2 * 8.0),
        focus_distance=3.5,
        t0=0.0,
        t1=0.0,
    )
    return scene, cam


def _runs(scene, obs, seeds) -> np.ndarray:
    out = []
    for seed in seeds:
        settings = RenderSettings(method="independent", spp=16, seed=seed, max_depth=4)
        images, _ = render_job(scene, [obs], settings)
        out.append(images[obs.name])
    return np.stack(out)


def _agree(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    """(max |z| of the view means per channel, chi2/dof of 4x4 blocks, its limit)."""
    zv = zscores(a.mean(axis=(1, 2)), b.mean(axis=(1, 2)))
    blocks_a = np.stack([block_means(r, 4) for r in a])
    blocks_b = np.stack([block_means(r, 4) for r in b])
    zb = zscores(blocks_a, blocks_b)
    return float(np.abs(zv).max()), chi2_per_dof(zb), chi2_limit(zb.size, len(a))


def test_box_light_and_emissive_quad_match_the_mitsuba_dict(tmp_path):
    """Meshes under a transformed group, preview surfaces, displayColor, a normalized
    rect light, an emissive quad and a thin-lens camera against the same scene
    written for Mitsuba by hand: view means and 4x4 block means within noise."""
    loaded = load_scene(str(_box_scene(tmp_path)))
    ref_dict, ref_cam = _box_dict()
    assert len(loaded.cameras) == 1 and not loaded.fallbacks
    cam = loaded.cameras[0].resized(ref_cam.width, ref_cam.height)
    np.testing.assert_allclose(cam.origin, ref_cam.origin, atol=1e-6)
    np.testing.assert_allclose(
        np.subtract(cam.target, cam.origin) / cam.focus_distance,
        np.subtract(ref_cam.target, ref_cam.origin),
        atol=1e-6,
    )
    assert cam.aperture_radius == pytest.approx(ref_cam.aperture_radius)
    assert cam.focus_distance == pytest.approx(ref_cam.focus_distance)
    np.testing.assert_allclose(cam.up, ref_cam.up, atol=1e-6)
    assert cam.fov == pytest.approx(ref_cam.fov, rel=1e-6)
    ours = _runs(loaded.scene, cam, range(RUNS))
    ref = _runs(mi.load_dict(ref_dict), ref_cam, range(100, 100 + RUNS))
    assert ours.mean() > 0.05  # lit
    z, chi2, limit = _agree(ours, ref)
    assert z < 4.0 and chi2 < limit, (z, chi2, limit)


def test_mesh_subsets_primvars_and_hierarchy(tmp_path):
    path = tmp_path / "subsets.usda"
    stage = us.new_stage(path, up="Z")
    group = UsdGeom.Xform.Define(stage, "/World/Group")
    us.place(group, translate=(1.0, 2.0, 3.0), scale=(2.0, 2.0, 2.0))
    box = us.cube(stage, "/World/Group/Box")
    # faceVarying normals (flat) and uvs, indexed: corners split into 24 vertices.
    normals = [(-1, 0, 0), (1, 0, 0), (0, -1, 0), (0, 1, 0), (0, 0, -1), (0, 0, 1)]
    box.CreateNormalsAttr([normals[f] for f in range(6) for _ in range(4)])
    box.SetNormalsInterpolation(UsdGeom.Tokens.faceVarying)
    st = UsdGeom.PrimvarsAPI(box).CreatePrimvar(
        "st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.faceVarying
    )
    st.Set([(0, 0), (1, 0), (1, 1), (0, 1)])
    st.SetIndices([0, 1, 2, 3] * 6)
    blue, _ = us.preview_material(stage, "/World/Looks/Blue", diffuseColor=(0.1, 0.2, 0.9))
    red, _ = us.preview_material(stage, "/World/Looks/Red", diffuseColor=(0.9, 0.1, 0.1))
    us.bind(box, blue)
    top = UsdGeom.Subset.CreateGeomSubset(box, "top", UsdGeom.Tokens.face, [3, 5], "materialBind")
    us.bind(top, red)
    us.light(stage, "SphereLight", "/World/Bulb", intensity=3.0)
    stage.GetRootLayer().Save()

    loaded = load_scene(str(path))
    shapes = {s.id(): s for s in loaded.scene.shapes()}
    assert set(shapes) == {"World-Group-Box", "World-Group-Box-top", "World-Bulb"}
    params = mi.traverse(loaded.scene)
    for sid, faces, colour in (("World-Group-Box", 4, 0.1), ("World-Group-Box-top", 2, 0.9)):
        v = np.array(params[f"{sid}.vertex_positions"]).reshape(-1, 3)
        n = np.array(params[f"{sid}.vertex_normals"]).reshape(-1, 3)
        assert len(params[f"{sid}.faces"]) == faces * 2 * 3 and len(v) == faces * 4
        # World space: 2 x the unit cube about (1, 2, 3) (Z-up kept as authored).
        assert v.min() >= -1e-6 and np.allclose(v.min(0), [0, 1, 2]) or faces == 2
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-6)
        assert params[f"{sid}.bsdf.base_color.value"][0][0] == pytest.approx(colour)
        assert len(params[f"{sid}.vertex_texcoords"]) == len(v) * 2
    # The +Y and +Z faces went to the subset, their normals with them.
    top_n = np.array(params["World-Group-Box-top.vertex_normals"]).reshape(-1, 3)
    assert {tuple(np.round(x).astype(int)) for x in top_n} == {(0, 1, 0), (0, 0, 1)}
    # Winding: every triangle's geometric normal is the authored normal.
    for sid in ("World-Group-Box", "World-Group-Box-top"):
        v = np.array(params[f"{sid}.vertex_positions"]).reshape(-1, 3)
        f = np.array(params[f"{sid}.faces"]).reshape(-1, 3)
        n = np.array(params[f"{sid}.vertex_normals"]).reshape(-1, 3)
        g = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        assert (np.einsum("ij,ij->i", g, n[f[:, 0]]) > 0).all()


def test_preview_surface_textures(tmp_path):
    """Texture orientation (st's t up), sRGB decoding, channels, scale and bias, and
    the inputs that map to principled's parameters."""
    img = np.zeros((2, 2, 4), np.uint8)
    img[0, :] = (255, 0, 0, 255)  # top row: red, opaque
    img[1, :] = (0, 128, 255, 0)  # bottom row, transparent
    mi.Bitmap(img, mi.Bitmap.PixelFormat.RGBA).write(str(tmp_path / "tex.png"))
    path = tmp_path / "tex.usda"
    stage = us.new_stage(path)
    quad = us.mesh(
        stage, "/World/Quad", [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], [[0, 1, 2, 3]]
    )
    uv = UsdGeom.PrimvarsAPI(quad).CreatePrimvar("uv", Sdf.ValueTypeNames.TexCoord2fArray, "vertex")
    uv.Set([(0, 0), (1, 0), (1, 1), (0, 1)])
    material, shader = us.preview_material(
        stage, "/World/Looks/M", metallic=0.25, ior=1.33, clearcoat=0.5, clearcoatRoughness=0.2
    )
    colour = us.texture(stage, "/World/Looks/M/Colour", "tex.png", varname="uv")
    rough = us.texture(
        stage,
        "/World/Looks/M/Rough",
        "tex.png",
        varname="uv",
        sourceColorSpace="raw",
        scale=(0.5, 0.5, 0.5, 0.5),
        bias=(0.1, 0.1, 0.1, 0.1),
    )
    us.connect(shader, "diffuseColor", colour, "rgb")
    us.connect(shader, "roughness", rough, "g")
    us.connect(shader, "opacity", colour, "a")
    shader.CreateInput("opacityThreshold", Sdf.ValueTypeNames.Float).Set(0.5)
    us.bind(quad, material)
    us.light(stage, "DomeLight", "/World/Sky")
    stage.GetRootLayer().Save()

    loaded = load_scene(str(path))
    assert loaded.fallbacks == ["tex.usda has no camera: one framing the stage's bounds is used"]
    shape = loaded.scene.shapes()[0]
    mask = shape.bsdf()
    assert mask.class_name() == "MaskBSDF"
    params = mi.traverse(loaded.scene)
    inner = "World-Quad.bsdf.nested_bsdf"
    principled = {k.split(f"{inner}.")[-1]: params[k] for k in params.keys() if inner in k}
    assert principled["metallic.value"][0] == pytest.approx(0.25)
    assert principled["clearcoat.value"][0] == pytest.approx(0.5)
    # principled's clearcoat alpha lerp(0.1, 0.001, gloss) equals USD's 0.2^2.
    gloss = principled["clearcoat_gloss.value"][0]
    assert 0.1 + (0.001 - 0.1) * gloss == pytest.approx(0.04, rel=1e-5)
    assert principled["eta"][0] == pytest.approx(1.33)

    top, bottom = (0.5, 0.75), (0.5, 0.25)  # USD st: t = 0.75 is the image's top row
    red, linear_128 = (1.0, 0.0, 0.0), (0.0, 0.2158605, 1.0)  # 128/255 decoded from sRGB
    surface = _child(mask, "nested_bsdf")
    for st, rgb, g, alpha in ((top, red, 0.0, 1.0), (bottom, linear_128, 128 / 255, 0.0)):
        si = dr.zeros(mi.SurfaceInteraction3f)
        si.uv = mi.Point2f(*st)
        np.testing.assert_allclose(
            np.ravel(surface.eval_attribute("base_color", si)), rgb, atol=1e-5
        )
        assert dr.ravel(surface.eval_attribute_1("roughness", si))[0] == pytest.approx(
            0.5 * g + 0.1
        )
        assert dr.ravel(mask.eval_attribute_1("opacity", si))[0] == pytest.approx(alpha)
    np.testing.assert_allclose(
        np.array(params["World-Quad.vertex_texcoords"]).reshape(-1, 2),
        [[0, 0], [1, 0], [1, 1], [0, 1]],
    )


def _child(obj, name: str):
    """The Mitsuba object ``obj`` holds as ``name`` (a nested BSDF, a texture)."""
    found = {}

    class Callback(mi.TraversalCallback):
        def put(self, key, value, flags):
            found[key] = value

    obj.traverse(Callback())
    return found[name]


def _moving_box(tmp_path, how: str):
    """A lit box moving by (1.2, 0, 0) over one second: ``how`` = "xform" (a
    time-sampled translate on its parent), "points" (time-sampled points) or
    "static" (not moving).  48 time codes per second, samples at 0 and 48."""
    path = tmp_path / f"{how}.usda"
    stage = us.new_stage(path, per_second=48.0)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(48)
    group = UsdGeom.Xform.Define(stage, "/World/Group")
    op = group.AddTranslateOp()
    op.Set(Gf.Vec3d(-0.6, 0.0, 0.0))
    points = np.array(us.CUBE_POINTS) * 0.5
    box = us.mesh(stage, "/World/Group/Box", points.tolist(), us.CUBE_QUADS)
    if how == "xform":
        op.Set(Gf.Vec3d(-0.6, 0.0, 0.0), 0.0)
        op.Set(Gf.Vec3d(0.6, 0.0, 0.0), 48.0)
    elif how == "points":
        box.GetPointsAttr().Set(points.tolist(), 0.0)
        box.GetPointsAttr().Set((points + [1.2, 0.0, 0.0]).tolist(), 48.0)
    floor = us.mesh(
        stage,
        "/World/Floor",
        [(-2, -0.25, 2), (2, -0.25, 2), (2, -0.25, -2), (-2, -0.25, -2)],
        [[0, 1, 2, 3]],
    )
    us.bind(
        floor, us.preview_material(stage, "/World/Looks/Floor", diffuseColor=(0.5, 0.5, 0.5))[0]
    )
    us.light(stage, "SphereLight", "/World/Bulb", intensity=20.0, radius=0.3)
    us.place(stage.GetPrimAtPath("/World/Bulb"), translate=(0.0, 1.5, 1.0))
    us.camera(stage, "/World/Cam", translate=(0.0, 0.3, 3.0), focalLength=25.0)
    stage.GetRootLayer().Save()
    return path


@pytest.mark.parametrize("how", ["xform", "points"])
def test_time_samples_match_the_job_files_track(tmp_path, how):
    """The stage's own motion and the [[animation]] track of the same motion on
    the static stage give the same frames (one seed)."""
    moving = load_scene(str(_moving_box(tmp_path, how)))
    assert moving.animation.time_range() == (0.0, 1.0)  # 48 codes at 48 per second
    track = Track("World-Group-Box", (Keyframe(0.0), Keyframe(1.0, translate=(1.2, 0.0, 0.0))))

    def frames(path, animation):
        job = mvpt.Job(scene=str(path), rig="frames:3:2", resolution=(16, 12), animation=animation)
        job.settings.spp = 4
        job.settings.seed = 7
        result = mvpt.render(job, progress=False)
        return [result.images[o.name] for o in result.observers]

    ours = frames(tmp_path / f"{how}.usda", None)
    theirs = frames(_moving_box(tmp_path, "static"), Animation(tracks=(track,)))
    assert not np.array_equal(ours[0], ours[2])  # it moves
    for a, b in zip(ours, theirs, strict=True):
        if how == "xform":  # the same samples; the splats' float sums in any order
            np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)
        else:  # USD interpolates the points in float32: last-bit differences
            np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)


def _ray(obs: Observer, u: float, v: float) -> np.ndarray:
    """The direction of ``obs``'s ray through film point (u, v) (right, down), via
    the Mitsuba sensor mvpt's cameras follow (mvpt.camera.sensor_dict)."""
    from mvpt.camera import sensor_dict

    sensor = mi.load_dict(sensor_dict(obs))
    ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(u, v), mi.Point2f(0.5, 0.5))
    return np.array([dr.ravel(c)[0] for c in (ray.d.x, ray.d.y, ray.d.z)])


def test_cameras_are_the_observers(tmp_path):
    """Focal length and apertures (tenths of a unit) to fov, offsets to the principal
    point, fStop and focusDistance to the thin lens r = (focalLength / 10) / (2 fStop);
    every camera an observer."""
    path = tmp_path / "cams.usda"
    stage = us.new_stage(path)
    us.cube(stage, "/World/Box")
    us.light(stage, "DistantLight", "/World/Sun", angle=0.0)
    shifted = us.camera(
        stage,
        "/World/Shifted",
        translate=(1.0, 2.0, 5.0),
        rotate=(-15.0, 20.0, 5.0),
        focalLength=35.0,
        horizontalAperture=32.0,
        verticalAperture=24.0,
        horizontalApertureOffset=3.0,
        verticalApertureOffset=-2.0,
        clippingRange=Gf.Vec2f(0.5, 100.0),
    )
    us.camera(
        stage,
        "/World/Lens",
        translate=(0.0, 0.0, 6.0),
        focalLength=50.0,
        fStop=2.8,
        focusDistance=6.0,
    )
    stage.GetRootLayer().Save()

    loaded = load_scene(str(path))
    assert [c.name for c in loaded.cameras] == ["Shifted", "Lens"]
    cam, lens = loaded.cameras
    assert (cam.width, cam.height) == (256, 192) and cam.near_clip == pytest.approx(0.5)
    assert cam.fov == pytest.approx(math.degrees(2 * math.atan(32.0 / 70.0)))
    frustum = UsdGeom.Camera(stage.GetPrimAtPath("/World/Shifted")).GetCamera().frustum
    big = cam.resized(320, 240)
    for u, v in ((0.5, 0.5), (0.0, 0.0), (1.0, 0.25), (0.3, 1.0)):
        want = frustum.ComputePickRay(Gf.Vec2d(2 * u - 1, 1 - 2 * v)).direction
        got = _ray(big, u, v)
        np.testing.assert_allclose(got, np.array(want) / np.linalg.norm(want), atol=1e-5)
    assert lens.aperture_radius == pytest.approx((50.0 / 10.0) / (2 * 2.8))
    assert lens.focus_distance == pytest.approx(6.0) and lens.target == pytest.approx((0, 0, 0))
    assert not shifted.GetFStopAttr().Get()  # pinhole
    assert cam.aperture_radius == 0.0

    job = mvpt.Job(scene=str(path), resolution=(8, 6))
    job.settings.spp = 1
    result = mvpt.render(job, progress=False)
    assert [o.name for o in result.observers] == ["Shifted", "Lens"]


def test_animated_camera_is_a_camera_track(tmp_path):
    path = tmp_path / "dolly.usda"
    stage = us.new_stage(path, per_second=24.0)
    us.cube(stage, "/World/Box")
    us.light(stage, "DomeLight", "/World/Sky")
    cam = UsdGeom.Camera.Define(stage, "/World/Cam")
    op = cam.AddTranslateOp()
    op.Set(Gf.Vec3d(0, 0, 5), 0.0)
    op.Set(Gf.Vec3d(2, 0, 5), 12.0)
    cam.CreateFocalLengthAttr().Set(50.0, 0.0)
    cam.GetFocalLengthAttr().Set(25.0, 12.0)
    stage.GetRootLayer().Save()

    loaded = load_scene(str(path))
    track = loaded.animation.camera
    assert track.times == (0.0, 0.5) and loaded.animation.is_static
    posed = track.at(loaded.cameras[0], 0.25)  # half way: 6 codes of 12
    assert posed.origin == pytest.approx((1.0, 0.0, 5.0))
    assert posed.fov == pytest.approx(math.degrees(2 * math.atan(20.955 / (2 * 37.5))))
    job = mvpt.Job(scene=str(path), rig="frames:2:4", resolution=(8, 8))
    job.settings.spp = 1
    result = mvpt.render(job, progress=False)
    # Frame i (4 fps, shutter 1/2) is posed at its mid-exposure t = (i + 1/4) / 4,
    # where the camera is at x = 2 t / 0.5.
    mids = [(i + 0.25) / 4 for i in range(2)]
    assert [o.origin[0] for o in result.observers] == pytest.approx([4.0 * t for t in mids])


def _toward(emitter, p=(0.0, 0.0, 0.0)):
    """(direction from p toward the emitter, value / pdf) of one emitter sample."""
    it = dr.zeros(mi.Interaction3f)
    it.p = mi.Point3f(*p)
    ds, weight = emitter.sample_direction(it, mi.Point2f(0.5, 0.5))
    return np.ravel(np.array(ds.d)), np.ravel(np.array(weight))


def test_lights(tmp_path):
    """Emission L = intensity 2^exposure color, normalize (area, the distant light's
    sizeFactor), directions (UsdLux emits along -Z)."""
    path = tmp_path / "lights.usda"
    stage = us.new_stage(path)
    sun = us.light(stage, "DistantLight", "/World/Sun", intensity=3.0, exposure=1.0, angle=0.0)
    us.place(sun, rotate=(-90.0, 0.0, 0.0))  # -Z turned to -Y: light going down
    haze = us.light(stage, "DistantLight", "/World/Haze", intensity=1.0, angle=10.0)
    us.place(haze, rotate=(0.0, 90.0, 0.0))  # -Z turned to -X
    bulb = us.light(stage, "SphereLight", "/World/Bulb", intensity=10.0, radius=0.5, normalize=True)
    us.place(bulb, translate=(0.0, 3.0, 0.0), scale=(2.0, 2.0, 2.0))
    disk = us.light(
        stage, "DiskLight", "/World/Disk", intensity=2.0, radius=0.25, color=Gf.Vec3f(1, 0.5, 0.25)
    )
    us.place(disk, translate=(0.0, 0.0, 4.0))
    panel = us.mesh(
        stage, "/World/Panel", [(0, 0, -3), (2, 0, -3), (2, 2, -3), (0, 2, -3)], [[0, 1, 2, 3]]
    )
    UsdLux.MeshLightAPI.Apply(panel.GetPrim())
    UsdLux.LightAPI(panel).CreateIntensityAttr(8.0)
    UsdLux.LightAPI(panel).CreateNormalizeAttr(True)
    stage.GetRootLayer().Save()

    loaded = load_scene(str(path))
    assert (
        "/World/Haze: angle 10 deg is not mapped: a directional light (hard shadows)"
        in loaded.fallbacks
    )
    params = mi.traverse(loaded.scene)
    emitters = {e.id(): e for e in loaded.scene.emitters()}
    d, value = _toward(emitters["World-Sun"])
    np.testing.assert_allclose(d, [0, 1, 0], atol=1e-6)
    np.testing.assert_allclose(value, 6.0, rtol=1e-6)  # 3 x 2^1, angle 0: E = L
    d, value = _toward(emitters["World-Haze"])
    np.testing.assert_allclose(d, [1, 0, 0], atol=1e-6)
    np.testing.assert_allclose(value, math.pi * math.sin(math.radians(5.0)) ** 2, rtol=1e-5)
    # normalize: 10 / (4 pi (0.5 x 2)^2)
    bulb = np.ravel(params["World-Bulb.emitter.radiance.value"])
    np.testing.assert_allclose(bulb, 10 / (4 * math.pi), rtol=1e-6)
    shapes = {s.id(): s for s in loaded.scene.shapes()}
    assert shapes["World-Bulb"].bbox().max.y == pytest.approx(4.0, rel=1e-5)  # 3 + 0.5 x 2
    disk_radiance = np.ravel(params["World-Disk.emitter.radiance.value"])
    np.testing.assert_allclose(disk_radiance, [2.0, 1.0, 0.5], rtol=1e-6)
    # The disk at z = 4 shines back toward the origin (along its -Z).
    # A mesh light: L / its area (2 x 2).
    np.testing.assert_allclose(np.ravel(params["World-Panel.emitter.radiance.value"]), 2.0)
    si = shapes["World-Disk"].eval_parameterization(mi.Point2f(0.5, 0.5))
    assert np.ravel(np.array(si.n))[2] == pytest.approx(-1.0)


@pytest.mark.parametrize("kind,pole", [("DomeLight", "Y"), ("DomeLight_1", "Z")])
def test_dome_light_orientation(tmp_path, kind, pole):
    """The dome's latlong map follows OpenEXR's convention (u = 1/2 along +Z, u = 1/4
    along +X, +Y the pole), turned by the dome's rotation; DomeLight_1 on a Z-up stage
    has its pole on +Z (R_x(90 deg))."""
    quarters = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0]], np.float32)
    image = np.repeat(np.repeat(quarters[None], 8, axis=0), 4, axis=1)  # 16 x 8
    mi.Bitmap(image).write(str(tmp_path / "sky.exr"))
    path = tmp_path / "dome.usda"
    stage = us.new_stage(path, up=pole)
    dome = us.light(stage, kind, "/World/Sky", intensity=2.0, color=Gf.Vec3f(1.0, 0.5, 0.25))
    dome.CreateTextureFileAttr("sky.exr")
    us.place(dome, rotate=(0.0, 0.0, 90.0) if pole == "Z" else (0.0, 90.0, 0.0))
    stage.GetRootLayer().Save()
    env = load_scene(str(path)).scene.environment()
    turn = (
        np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
        if pole == "Z"
        else np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0.0]])
    )
    to_z = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]]) if pole == "Z" else np.eye(3)
    for q in range(4):
        u = (q + 0.5) / 4
        lon = (0.5 - u) * 2 * math.pi  # OpenEXR: u = 1/2 - longitude / 2 pi
        d = turn @ to_z @ np.array([math.sin(lon), 0.0, math.cos(lon)])
        si = dr.zeros(mi.SurfaceInteraction3f)
        si.wi = mi.Vector3f(*(-d).tolist())
        np.testing.assert_allclose(
            np.ravel(np.array(env.eval(si))), 2.0 * quarters[q] * [1, 0.5, 0.25], atol=1e-5
        )


def test_envmap_option_lights_a_stage_without_a_dome(tmp_path):
    mi.Bitmap(np.ones((4, 8, 3), np.float32)).write(str(tmp_path / "sky.exr"))
    path = tmp_path / "bare.usda"
    stage = us.new_stage(path, up="Z")
    us.cube(stage, "/World/Box")
    stage.GetRootLayer().Save()
    bare = load_scene(str(path))
    assert bare.scene.environment() is None
    assert any("has no lights" in line for line in bare.fallbacks)
    lit = load_scene(str(path), options=ImportOptions(envmap=str(tmp_path / "sky.exr")))
    assert lit.scene.environment() is not None
    assert not any("has no lights" in line for line in lit.fallbacks)
    # No camera: one framing the box from -Y, Z up.
    cam = lit.cameras[0]
    assert (
        cam.up == (0.0, 0.0, 1.0)
        and cam.origin[1] < -1.0
        and cam.target == pytest.approx((0, 0, 0))
    )


def test_instances_and_gprims(tmp_path):
    """Instanceable prims are expanded (an id per instance proxy); Cube and Sphere
    gprims are meshes."""
    path = tmp_path / "inst.usda"
    stage = us.new_stage(path)
    proto = UsdGeom.Xform.Define(stage, "/Proto")
    proto.GetPrim().SetSpecifier(Sdf.SpecifierClass)
    ball = UsdGeom.Sphere.Define(stage, "/Proto/Ball")
    ball.CreateRadiusAttr(0.5)
    for i, x in enumerate((-1.0, 1.0)):
        inst = UsdGeom.Xform.Define(stage, f"/World/Inst{i}")
        inst.GetPrim().GetReferences().AddInternalReference("/Proto")
        inst.GetPrim().SetInstanceable(True)
        us.place(inst, translate=(x, 0.0, 0.0))
    box = UsdGeom.Cube.Define(stage, "/World/Crate")
    box.CreateSizeAttr(0.5)
    stage.GetRootLayer().Save()
    loaded = load_scene(str(path))
    boxes = {s.id(): s.bbox() for s in loaded.scene.shapes()}
    assert set(boxes) == {"World-Inst0-Ball", "World-Inst1-Ball", "World-Crate"}
    assert boxes["World-Inst1-Ball"].center().x == pytest.approx(1.0, abs=1e-6)
    assert boxes["World-Inst1-Ball"].extents().y == pytest.approx(1.0, rel=1e-3)
    np.testing.assert_allclose(np.array(boxes["World-Crate"].extents()), 0.5, rtol=1e-6)


def test_render_settings_pick_the_camera_and_film(tmp_path):
    from pxr import UsdRender

    path = tmp_path / "settings.usda"
    stage = us.new_stage(path)
    us.cube(stage, "/World/Box")
    us.camera(stage, "/World/Wide", focalLength=20.0)
    us.camera(stage, "/World/Hero", horizontalAperture=36.0, verticalAperture=24.0)
    settings = UsdRender.Settings.Define(stage, "/Render/Settings")
    settings.CreateResolutionAttr(Gf.Vec2i(64, 32))
    settings.CreateCameraRel().SetTargets(["/World/Hero"])
    stage.SetMetadata("renderSettingsPrimPath", "/Render/Settings")
    stage.GetRootLayer().Save()
    hero, wide = load_scene(str(path)).cameras
    assert (hero.name, wide.name) == ("Hero", "Wide")
    assert (hero.width, hero.height) == (64, 32)
    # expandAperture: the 2:1 image is wider than the 3:2 aperture, 24 x 2 wide.
    assert hero.fov == pytest.approx(math.degrees(2 * math.atan(48.0 / (2 * 50.0))))


def test_subdivision_surfaces_render_their_cage_with_smooth_normals(tmp_path):
    path = tmp_path / "subdiv.usda"
    stage = us.new_stage(path)
    us.cube(stage, "/World/Box").CreateSubdivisionSchemeAttr("catmullClark")
    us.light(stage, "DomeLight", "/World/Sky")
    us.camera(stage, "/World/Cam")
    stage.GetRootLayer().Save()
    loaded = load_scene(str(path))
    assert loaded.fallbacks == [
        "/World/Box: subdivisionScheme 'catmullClark' is not subdivided: its control cage is "
        "rendered"
    ]
    params = mi.traverse(loaded.scene)
    v = np.array(params["World-Box.vertex_positions"]).reshape(-1, 3)
    n = np.array(params["World-Box.vertex_normals"]).reshape(-1, 3)
    assert len(v) == 8  # the corners shared: nothing splits them
    np.testing.assert_allclose(n, v / np.linalg.norm(v, axis=1, keepdims=True), atol=1e-6)
