"""glTF 2.0 scenes: meshes, materials, lights, cameras and animation (mvpt.scene.gltf).

Every file is written in the test with pygltflib (tests/gltf_build.py).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from gltf_build import GltfBuilder, box, quad
from mcstats import block_means, chi2_limit, chi2_per_dof, zscores

import mvpt
from mvpt.errors import MvptError
from mvpt.scene.animation import parse_animation
from mvpt.scene.gltf_animation import Sampler
from mvpt.scene.loader import ImportOptions, load_scene

S = math.sqrt(0.5)
X90 = [S, 0.0, 0.0, S]  # a quarter turn about +X (x, y, z, w): +Z -> -Y (quads face down)
DOWN = [-S, 0.0, 0.0, S]  # the opposite turn: +Z -> +Y, -Z -> -Y (cameras and lights look down)


def diffuse(b: GltfBuilder, rgb=(0.8, 0.8, 0.8), name="white", **fields) -> int:
    return b.material(
        name=name,
        pbrMetallicRoughness={
            "baseColorFactor": [*rgb, 1.0],
            "metallicFactor": 0.0,
            "roughnessFactor": 1.0,
        },
        **fields,
    )


def lamp_material(b: GltfBuilder, strength: float) -> int:
    b.use("KHR_materials_emissive_strength")
    return b.material(
        name="lamp",
        emissiveFactor=[1.0, 0.9, 0.8],
        extensions={"KHR_materials_emissive_strength": {"emissiveStrength": strength}},
    )


def render(path, spp=8, seed=0, **job) -> mvpt.RenderResult:
    j = mvpt.Job().with_overrides(scene=str(path), spp=spp, seed=seed, quiet=True, **job)
    return mvpt.render(j, progress=False)


def positions(scene, sid: str) -> np.ndarray:
    import mitsuba as mi

    return np.array(mi.traverse(scene)[f"{sid}.vertex_positions"]).reshape(-1, 3)


# ---------------------------------------------------------------------------
# A box with an emissive quad against the same scene as a Mitsuba dict
# ---------------------------------------------------------------------------

ROOM_STRENGTH = 6.0


def room_gltf(tmp_path):
    """A 2 m box seen from inside, a quad light under its ceiling, a camera at z = 0.9."""
    b = GltfBuilder()
    white = diffuse(b, doubleSided=True)
    red = b.material(
        name="red",
        pbrMetallicRoughness={
            "baseColorFactor": [0.7, 0.1, 0.1, 1],
            "metallicFactor": 0.0,
            "roughnessFactor": 0.4,
        },
    )
    p, n, i = box((2, 2, 2))
    qp, qn, qu, qi = quad(0.5, 0.5)
    cp, cn, ci = box((0.5, 0.5, 0.5))
    nodes = [
        b.node(name="room", mesh=b.mesh(p, i, n, material=white)),
        b.node(
            name="lamp",
            mesh=b.mesh(qp, qi, qn, qu, material=lamp_material(b, ROOM_STRENGTH)),
            translation=[0, 0.95, 0],
            rotation=X90,
        ),
        b.node(name="cube", mesh=b.mesh(cp, ci, cn, material=red), translation=[0.2, -0.75, -0.3]),
        b.node(name="cam", camera=b.camera(math.radians(60), aspect=1.5), translation=[0, 0, 0.9]),
    ]
    b.scene(nodes)
    return b.save(tmp_path / "room.glb")


def room_dict(width: int, height: int) -> dict:
    """The same scene written by hand for Mitsuba, with its own sensor (fov along y)."""
    import mitsuba as mi

    T = mi.ScalarTransform4f

    def principled(rgb, roughness, metallic=0.0):
        return {
            "type": "principled",
            "base_color": {"type": "rgb", "value": rgb},
            "metallic": metallic,
            "roughness": roughness,
        }

    return {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 8},
        "room": {"type": "cube", "bsdf": {"type": "twosided", "bsdf": principled([0.8] * 3, 1.0)}},
        "lamp": {
            "type": "rectangle",
            "to_world": T().translate([0, 0.95, 0]).rotate([1, 0, 0], 90).scale(0.25),
            "bsdf": principled([1.0] * 3, 1.0, metallic=1.0),  # glTF's default material
            "emitter": {
                "type": "area",
                "radiance": {"type": "rgb", "value": [ROOM_STRENGTH * c for c in (1, 0.9, 0.8)]},
            },
        },
        "cube": {
            "type": "cube",
            "to_world": T().translate([0.2, -0.75, -0.3]).scale(0.25),
            "bsdf": principled([0.7, 0.1, 0.1], 0.4),
        },
        "sensor": {
            "type": "perspective",
            "fov": 60.0,
            "fov_axis": "y",
            "near_clip": 0.01,
            "to_world": T().look_at([0, 0, 0.9], [0, 0, -1], [0, 1, 0]),
            "film": {
                "type": "hdrfilm",
                "width": width,
                "height": height,
                "rfilter": {"type": "box"},
                "pixel_format": "rgb",
            },
        },
    }


def test_room_matches_the_mitsuba_dict_within_noise(tmp_path):
    import mitsuba as mi

    (w, h), runs, spp = (24, 16), 6, 16
    path = room_gltf(tmp_path)
    job = dict(method="independent", resolution=(w, h))
    ours = np.stack([render(path, spp, 100 + r, **job).images["cam"] for r in range(runs)])
    scene = mi.load_dict(room_dict(w, h))
    theirs = np.stack([np.array(mi.render(scene, spp=spp, seed=500 + r)) for r in range(runs)])
    assert ours.shape == theirs.shape == (runs, h, w, 3)
    z_mean = zscores(ours.mean(axis=(1, 2)), theirs.mean(axis=(1, 2)))
    assert np.all(np.abs(z_mean) < 4.5), z_mean
    blocks = zscores(
        np.stack([block_means(x, 4) for x in ours]), np.stack([block_means(x, 4) for x in theirs])
    )
    assert chi2_per_dof(blocks) < chi2_limit(blocks.size, runs), chi2_per_dof(blocks)
    assert ours.mean() > 0.05  # lit, not black


# ---------------------------------------------------------------------------
# Scene graph, cameras, lights
# ---------------------------------------------------------------------------


def test_node_hierarchy_transforms_vertices_to_world(tmp_path):
    b = GltfBuilder()
    p, n, i = box((1, 1, 1))
    mesh = b.mesh(p, i, n, material=diffuse(b))
    child = b.node(name="child", mesh=mesh, translation=[1.0, 0, 0], scale=[1, 2, 1])
    mirror = b.node(name="mirror", mesh=mesh, scale=[-1, 1, 1], translation=[0, 0, -3])
    parent = b.node(name="parent", children=[child], translation=[0, 1, 0], rotation=X90)
    b.scene([parent, mirror, b.node(camera=b.camera(0.8), translation=[0, 0, 5])])
    loaded = load_scene(str(b.save(tmp_path / "tree.gltf")))
    assert {s.id() for s in loaded.scene.shapes()} == {"child", "mirror"}
    # world = T(0,1,0) R_x(90) T(1,0,0) S(1,2,1): (x, y, z) -> (x + 1, 1 - z, 2 y)
    expect = np.stack([p[:, 0] + 1, 1 - p[:, 2], 2 * p[:, 1]], axis=1)
    np.testing.assert_allclose(positions(loaded.scene, "child"), expect, atol=1e-6)
    # A mirroring node keeps faces facing out: its winding is reversed (spec 3.7.4).
    import mitsuba as mi

    prm = mi.traverse(loaded.scene)
    v = positions(loaded.scene, "mirror")
    f = np.array(prm["mirror.faces"]).reshape(-1, 3)
    normal = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    outward = (v[f].mean(axis=1) - [0, 0, -3]) * normal
    assert np.all(outward.sum(axis=1) > 0)


def test_cameras_become_observers_with_yfov_and_aspect(tmp_path):
    b = GltfBuilder()
    yfov = math.radians(30)
    wide = b.camera(yfov, aspect=1.5)
    square = b.camera(yfov)
    b.doc["cameras"].append(
        {"type": "orthographic", "orthographic": {"xmag": 1, "ymag": 1, "zfar": 10, "znear": 0.1}}
    )
    p, n, i = box()
    b.scene(
        [
            b.node(name="box", mesh=b.mesh(p, i, n, material=lamp_material(b, 1.0))),
            b.node(name="wide", camera=wide, translation=[0, 0, 4]),
            # Looks down -Z of its frame: turned a quarter about +X it looks down -Y.
            b.node(name="top", camera=square, translation=[0, 4, 0], rotation=DOWN),
            b.node(name="ortho", camera=2, translation=[4, 0, 0]),
        ]
    )
    loaded = load_scene(str(b.save(tmp_path / "cams.glb")))
    wide_cam, top = loaded.cameras
    assert (wide_cam.name, wide_cam.width, wide_cam.height) == ("wide", 384, 256)
    assert wide_cam.fov == pytest.approx(math.degrees(2 * math.atan(math.tan(yfov / 2) * 1.5)))
    assert top.fov == pytest.approx(30.0) and top.width == top.height == 256
    np.testing.assert_allclose(np.subtract(top.target, top.origin), [0, -1, 0], atol=1e-9)
    np.testing.assert_allclose(top.up, [0, 0, -1], atol=1e-9)
    assert any("orthographic camera not supported" in f and "/ortho" in f for f in loaded.fallbacks)
    # Camera count equals observer count (no rig: the file's own cameras).
    result = render(tmp_path / "cams.glb", spp=1, resolution=(8, 8))
    assert [o.name for o in result.observers] == ["wide", "top"]


def _lit_plane(tmp_path, light: dict, light_node: dict) -> mvpt.RenderResult:
    """A diffuse plane (albedo 0.5, no specular: ior 1) at y = 0 seen straight down by a
    narrow camera, lit only by ``light``; the image is then rho/pi E everywhere."""
    b = GltfBuilder()
    b.use("KHR_materials_ior")
    plane = diffuse(b, (0.5, 0.5, 0.5), extensions={"KHR_materials_ior": {"ior": 1.0}})
    qp, qn, qu, qi = quad(20, 20)
    nodes = [
        b.node(name="plane", mesh=b.mesh(qp, qi, qn, qu, material=plane), rotation=DOWN),
        b.node(name="cam", camera=b.camera(math.radians(2)), translation=[0, 3, 0], rotation=DOWN),
        b.node(name="light", **light_node, extensions={"KHR_lights_punctual": {"light": 0}}),
    ]
    b.light(**light)
    b.scene(nodes)
    return render(b.save(tmp_path / "lit.glb"), spp=4, resolution=(8, 8), max_depth=2)


@pytest.mark.parametrize(
    "light, node, irradiance",
    [
        # I = 683 cd = 1 W/sr at 2 m: E = 1/4 W/m^2.
        ({"type": "point", "intensity": 683.0}, {"translation": [0, 2, 0]}, 0.25),
        (
            {"type": "spot", "intensity": 1366.0, "spot": {"innerConeAngle": 0.3}},
            {"translation": [0, 2, 0], "rotation": DOWN},
            0.5,
        ),
        ({"type": "directional", "intensity": 341.5}, {"rotation": DOWN}, 0.5),
    ],
)
def test_punctual_lights_convert_photometric_units(tmp_path, light, node, irradiance):
    image = _lit_plane(tmp_path, light, node).images["cam"]
    # L = rho / pi E, E = I / 683 / d^2 (point, spot) or E_lux / 683 (directional).
    np.testing.assert_allclose(image.mean(), 0.5 / math.pi * irradiance, rtol=2e-3)


def test_environment_map_lights_the_scene(tmp_path):
    from mvpt.io import write_exr

    env = write_exr(tmp_path / "sky.exr", np.full((8, 16, 3), 0.25, np.float32))
    b = GltfBuilder()
    p, n, i = box((0.1, 0.1, 0.1))
    b.scene(
        [
            b.node(name="speck", mesh=b.mesh(p, i, n, material=diffuse(b)), translation=[0, 5, 0]),
            b.node(name="cam", camera=b.camera(0.5), translation=[0, 0, 3]),
        ]
    )
    path = b.save(tmp_path / "empty.glb")
    image = render(path, spp=1, resolution=(8, 8), envmap=str(env)).images["cam"]
    np.testing.assert_allclose(image, 0.25, rtol=1e-5)
    assert any("no light" in f for f in load_scene(str(path)).fallbacks)
    with pytest.raises(MvptError, match="does not exist"):
        load_scene(str(path), options=ImportOptions(envmap=str(tmp_path / "none.exr")))
    with pytest.raises(MvptError, match="takes no environment map"):
        load_scene("cornell-box", options=ImportOptions(envmap=str(env)))


# ---------------------------------------------------------------------------
# Materials and textures
# ---------------------------------------------------------------------------


def _emission_at(scene, points) -> np.ndarray:
    """The emitted radiance seen from +Z at each (x, y) of the quad in z = 0."""
    import mitsuba as mi

    pts = np.asarray(points, dtype=np.float32)
    ray = mi.Ray3f(mi.Point3f(pts[:, 0], pts[:, 1], np.full(len(pts), 2.0, np.float32)),
                   mi.Vector3f(0, 0, -1))  # fmt: skip
    si = scene.ray_intersect(ray)
    value = si.emitter(scene).eval(si, si.is_valid())
    return np.array(value).T


def test_textures_uv_origin_and_texture_transform(tmp_path):
    # A 2x2 image: top row red, green; bottom row blue, white (sRGB 255 -> linear 1).
    texels = np.array(
        [[[255, 0, 0, 255], [0, 255, 0, 255]], [[0, 0, 255, 255], [255, 255, 255, 255]]]
    )
    corners = [(-0.25, 0.25), (0.25, 0.25), (-0.25, -0.25), (0.25, -0.25)]  # TL TR BL BR
    red, green, blue, white = np.eye(3)[0], np.eye(3)[1], np.eye(3)[2], np.ones(3)
    expected = {
        None: [red, green, blue, white],
        # Offset (0, 1), a quarter turn: the image turned clockwise (the README's example).
        (0.0, 1.0, math.pi / 2): [blue, red, white, green],
    }
    for transform, colours in expected.items():
        b = GltfBuilder()
        info = {"index": b.image(texels)}
        if transform is not None:
            b.use("KHR_texture_transform")
            info["extensions"] = {
                "KHR_texture_transform": {"offset": transform[:2], "rotation": transform[2]}
            }
        glow = b.material(emissiveFactor=[1, 1, 1], emissiveTexture=info)
        qp, qn, qu, qi = quad(1, 1)
        b.scene([b.node(name="q", mesh=b.mesh(qp, qi, qn, qu, material=glow))])
        loaded = load_scene(str(b.save(tmp_path / "tex.glb")))
        np.testing.assert_allclose(_emission_at(loaded.scene, corners), colours, atol=1e-6)


def test_material_mapping_and_alpha_modes(tmp_path):
    b = GltfBuilder()
    for e in ("KHR_materials_transmission", "KHR_materials_ior"):
        b.use(e)
    glass = {"KHR_materials_transmission": {"transmissionFactor": 1.0},
             "KHR_materials_ior": {"ior": 1.33}}  # fmt: skip
    mats = [
        b.material(
            name="glass",
            pbrMetallicRoughness={"metallicFactor": 0.0, "roughnessFactor": 0.0},
            extensions=glass,
        ),  # fmt: skip
        b.material(
            name="frosted",
            pbrMetallicRoughness={"metallicFactor": 0.0, "roughnessFactor": 0.3},
            extensions=glass,
        ),  # fmt: skip
        b.material(
            name="gauze",
            alphaMode="MASK",
            alphaCutoff=0.5,
            pbrMetallicRoughness={"baseColorFactor": [1, 1, 1, 0.3]},
        ),  # fmt: skip
        b.material(
            name="solid",
            alphaMode="MASK",
            doubleSided=True,
            pbrMetallicRoughness={"baseColorFactor": [1, 1, 1, 0.7]},
        ),  # fmt: skip
        b.material(
            name="veil",
            alphaMode="BLEND",
            pbrMetallicRoughness={"baseColorFactor": [1, 1, 1, 0.25]},
        ),  # fmt: skip
        b.material(name="ao", occlusionTexture={"index": b.image(np.full((1, 1, 4), 255))}),
    ]
    qp, qn, qu, qi = quad(1, 1)
    b.scene([b.node(name=f"q{k}", mesh=b.mesh(qp, qi, qn, qu, material=m),
                    translation=[2.0 * k, 0, 0]) for k, m in enumerate(mats)])  # fmt: skip
    loaded = load_scene(str(b.save(tmp_path / "mats.glb")))
    summary = dict(m.split(": ", 1) for m in loaded.materials)
    assert summary["glass"] == "dielectric"
    assert summary["frosted"] == "roughdielectric"
    assert summary["gauze"] == "principled, alpha mask"  # alpha 0.3 < 0.5: cut out
    assert summary["solid"] == "principled, two-sided"  # alpha 0.7 >= 0.5: opaque
    assert summary["veil"] == "principled, alpha blend"
    bsdfs = {s.id(): s.bsdf() for s in loaded.scene.shapes()}
    assert "eta = 1.33," in str(bsdfs["q0"])
    text = "\n".join(loaded.fallbacks)
    assert "occlusionTexture ignored" in text and "material 'ao'" in text
    assert "stochastic opacity" in text


def test_alpha_mask_shows_what_is_behind(tmp_path):
    b = GltfBuilder()
    qp, qn, qu, qi = quad(4, 4)
    cut = b.material(alphaMode="MASK", pbrMetallicRoughness={"baseColorFactor": [1, 1, 1, 0.1]})
    glow = b.material(emissiveFactor=[0.5, 0.5, 0.5])
    b.scene(
        [
            b.node(name="front", mesh=b.mesh(qp, qi, qn, qu, material=cut)),
            b.node(name="back", mesh=b.mesh(qp, qi, qn, qu, material=glow), translation=[0, 0, -1]),
            b.node(name="cam", camera=b.camera(0.3), translation=[0, 0, 3]),
        ]
    )
    image = render(b.save(tmp_path / "cut.glb"), spp=2, resolution=(8, 8)).images["cam"]
    np.testing.assert_allclose(image, 0.5, rtol=1e-5)


# ---------------------------------------------------------------------------
# Animation
# ---------------------------------------------------------------------------


def moving_box(tmp_path, animated: bool, name="shot.glb"):
    b = GltfBuilder()
    p, n, i = box((0.6, 0.6, 0.6))
    qp, qn, qu, qi = quad(1.5, 1.5)
    nodes = [
        b.node(name="box", mesh=b.mesh(p, i, n, material=diffuse(b, (0.7, 0.5, 0.3)))),
        b.node(
            name="floor",
            mesh=b.mesh(qp, qi, qn, qu, material=diffuse(b)),
            translation=[0, -0.3, 0],
            rotation=DOWN,
        ),  # fmt: skip
        b.node(
            name="lamp",
            mesh=b.mesh(qp, qi, qn, qu, material=lamp_material(b, 4.0)),
            translation=[0, 1.5, 0],
            rotation=X90,
        ),  # fmt: skip
        b.node(name="cam", camera=b.camera(math.radians(50)), translation=[0, 0.3, 3]),
    ]
    if animated:
        b.animation([(0, "translation", [0, 1], [[0, 0, 0], [0.5, 0, 0]], "LINEAR")], "slide")
    b.scene(nodes)
    return b.save(tmp_path / name)


def test_animated_translation_matches_the_toml_track(tmp_path):
    rig = dict(rig="frames:3:2:2", resolution=(12, 12), method="multiview")
    gltf = render(moving_box(tmp_path, True), spp=4, seed=3, **rig)
    track = parse_animation(
        [{"id": "box", "keys": [{"t": 0.0}, {"t": 1.0, "translate": [0.5, 0, 0]}]}], None
    )
    static = moving_box(tmp_path, False, "static.glb")
    toml = render(static, spp=4, seed=3, animation=track, **rig)
    assert [o.t0 for o in gltf.observers] == [0.0, 0.5, 1.0] == [o.t0 for o in toml.observers]
    for name, image in gltf.images.items():
        np.testing.assert_array_equal(image, toml.images[name])
    # Frames without FPS span the animation's time range.
    loaded = load_scene(str(moving_box(tmp_path, True)))
    assert loaded.animations == ("slide",) and loaded.time_range == (0.0, 1.0)
    spanned = mvpt.api.resolve_observers(
        mvpt.Job(scene="x.glb", rig="frames:5::2"), loaded.cameras, loaded.animation,
        time_range=loaded.time_range,
    )  # fmt: skip
    assert [o.t0 for o in spanned] == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert spanned[0].t1 == pytest.approx(0.5)


def test_cubicspline_sampler_at_mid_keys(tmp_path):
    times = np.array([0.0, 2.0, 3.0])
    v = np.array([[0, 0, 0], [1, 2, 0], [0, 0, 1]], float)
    a = np.array([[0, 0, 0], [3, 0, 1], [1, 1, 1]], float)  # in-tangents
    bt = np.array([[1, -1, 0], [0, 2, 0], [0, 0, 0]], float)  # out-tangents
    values = np.stack([a, v, bt], axis=1).reshape(-1, 3)
    # p(1/2) = (v_k + v_k+1) / 2 + d (b_k - a_k+1) / 8 (the Hermite basis at s = 1/2).
    expect = [(v[k] + v[k + 1]) / 2 + (times[k + 1] - times[k]) * (bt[k] - a[k + 1]) / 8
              for k in range(2)]  # fmt: skip
    sampler = Sampler(times, values, "CUBICSPLINE")
    np.testing.assert_allclose(sampler.at(1.0), expect[0], atol=1e-12)
    np.testing.assert_allclose(sampler.at(2.5), expect[1], atol=1e-12)
    np.testing.assert_allclose(sampler.at(2.0), v[1])
    np.testing.assert_allclose(sampler.at(-1.0), v[0])
    np.testing.assert_allclose(Sampler(times, v, "STEP").at(1.9), v[0])
    # The same sampler in a file drives the node's translation.
    b = GltfBuilder()
    p, n, i = box()
    b.scene([b.node(name="box", mesh=b.mesh(p, i, n, material=lamp_material(b, 1.0)))])
    b.animation([(0, "translation", times, values, "CUBICSPLINE")])
    loaded = load_scene(str(b.save(tmp_path / "cubic.glb")))
    (track,) = loaded.animation.imported
    np.testing.assert_allclose(track.transform(1.0)[:3, 3], expect[0], atol=1e-6)
    np.testing.assert_allclose(track.transform(2.5)[:3, 3], expect[1] - v[0], atol=1e-6)


def test_morph_targets_and_skinning_move_vertices(tmp_path):
    import mitsuba as mi  # noqa: F401  (the backend is set by conftest)

    b = GltfBuilder()
    qp, qn, qu, qi = quad(1, 1)
    lift = np.zeros_like(qp)
    lift[0] = [0, 0, 1]  # the top-left corner rises by 1 at full weight
    morph = b.mesh(qp, qi, qn, qu, material=diffuse(b), targets=[lift])
    # Skin: a strip along x, x >= 0.5 bound to joint 1, the rest to joint 0.
    sp = np.array([[x, y, 0] for x in (0.0, 0.5, 1.0) for y in (0.0, 0.1)], np.float32)
    si = np.array([0, 2, 1, 1, 2, 3, 2, 4, 3, 3, 4, 5], np.uint32)
    joints = np.array([[0 if x < 0.5 else 1, 0, 0, 0] for x, _, _ in sp])
    weights = np.tile([1.0, 0, 0, 0], (len(sp), 1)).astype(np.float32)
    skinned = b.mesh(sp, si, material=diffuse(b), joints=joints, weights=weights)
    root = b.node(name="root")  # 0
    tip = b.node(name="tip", translation=[0.5, 0, 0])  # 1, child of root
    b.doc["nodes"][root]["children"] = [tip]
    b.doc["skins"] = [{"joints": [root, tip], "inverseBindMatrices": b.accessor(
        np.stack([np.eye(4), np.linalg.inv(np.array(
            [[1, 0, 0, 0.5], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]))]).transpose(0, 2, 1)
        .reshape(2, 16))}]  # fmt: skip
    flap = b.node(name="flap", mesh=morph, translation=[0, 0, -2])
    arm = b.node(name="arm", mesh=skinned, skin=0)
    b.animation(
        [
            (flap, "weights", [0.0, 1.0], [[0.0], [1.0]], "LINEAR"),
            (tip, "rotation", [0.0, 1.0], [[0, 0, 0, 1], [0, 0, S, S]], "LINEAR"),
        ],
        "bend",
    )
    b.scene([root, flap, arm])
    loaded = load_scene(str(b.save(tmp_path / "deform.glb")))
    bound = loaded.animation.bind(loaded.scene)
    for t in (0.25, 1.0):
        bound.set_time(t)
        flap_v = positions(loaded.scene, "flap")
        np.testing.assert_allclose(flap_v, qp + [0, 0, -2] + t * lift, atol=1e-6)
        # The tip turns about z by 90 t degrees at x = 0.5; its vertices go with it.
        a = math.radians(90 * t)
        rel = sp - [0.5, 0, 0]
        turned = np.stack(
            [
                0.5 + rel[:, 0] * math.cos(a) - rel[:, 1] * math.sin(a),
                rel[:, 0] * math.sin(a) + rel[:, 1] * math.cos(a),
                rel[:, 2],
            ],
            1,
        )
        expect = np.where((sp[:, 0] >= 0.5)[:, None], turned, sp)
        np.testing.assert_allclose(positions(loaded.scene, "arm"), expect, atol=1e-6)
    bound.restore()


def test_animated_camera_moves_the_frames(tmp_path):
    b = GltfBuilder()
    p, n, i = box()
    b.scene(
        [
            b.node(name="box", mesh=b.mesh(p, i, n, material=lamp_material(b, 1.0))),
            b.node(name="cam", camera=b.camera(0.8), translation=[0, 0, 4]),
        ]
    )
    b.animation([(1, "translation", [1.0, 3.0], [[0, 0, 4], [2, 0, 4]], "LINEAR")], "dolly")
    loaded = load_scene(str(b.save(tmp_path / "dolly.glb")))
    assert loaded.animation.is_static and loaded.time_range == (1.0, 3.0)
    assert loaded.cameras[0].t0 == loaded.cameras[0].t1 == 1.0
    frames = mvpt.api.resolve_observers(
        mvpt.Job(scene="x.glb", rig="frames:3:1:0.5"), loaded.cameras, loaded.animation,
        time_range=loaded.time_range,
    )  # fmt: skip
    assert [o.t0 for o in frames] == [1.0, 2.0, 3.0]
    # Each frame's pose at its mid-exposure, t0 + 1/4: x = t - 1 (clamped after t = 3).
    assert [o.origin[0] for o in frames] == pytest.approx([0.25, 1.25, 2.0])


def test_named_animation(tmp_path):
    b = GltfBuilder()
    p, n, i = box()
    b.scene([b.node(name="box", mesh=b.mesh(p, i, n, material=lamp_material(b, 1.0)))])
    b.animation([(0, "translation", [0, 1], [[0, 0, 0], [1, 0, 0]], "LINEAR")], "walk")
    b.animation([(0, "translation", [0, 4], [[0, 0, 0], [0, 1, 0]], "STEP")], "jump")
    path = str(b.save(tmp_path / "two.glb"))
    assert load_scene(path).time_range == (0.0, 1.0)
    jump = load_scene(path, options=ImportOptions(animation="jump"))
    assert jump.animations == ("walk", "jump") and jump.time_range == (0.0, 4.0)
    with pytest.raises(MvptError, match="no animation 'run'; its animations are walk, jump"):
        load_scene(path, options=ImportOptions(animation="run"))


# ---------------------------------------------------------------------------
# Bad files
# ---------------------------------------------------------------------------


def _small_glb(tmp_path):
    b = GltfBuilder()
    p, n, i = box()
    b.scene([b.node(name="box", mesh=b.mesh(p, i, n, material=lamp_material(b, 1.0)))])
    return b.save(tmp_path / "small.glb")


@pytest.mark.parametrize("keep", [10, 40, 0.5, -4])
def test_truncated_glb_is_one_error_line(tmp_path, keep):
    data = _small_glb(tmp_path).read_bytes()
    cut = tmp_path / "cut.glb"
    cut.write_bytes(data[: int(len(data) * keep) if isinstance(keep, float) else keep])
    with pytest.raises(MvptError) as e:
        load_scene(str(cut))
    msg = str(e.value)
    assert msg.startswith(str(cut)) and "\n" not in msg
    assert "truncated" in msg or "not valid glTF JSON" in msg


def test_malformed_json_is_one_error_line(tmp_path):
    path = tmp_path / "bad.gltf"
    for text, words in [
        ('{"asset": {"version": "2.0"}, "nodes": [{"children": 5}]}', "cannot read this glTF"),
        ('{"asset": {"version": "1.0"}}', "mvpt reads glTF 2.0"),
        ('{"asset": {"version": "2.0"}, "nodes": [', "not valid glTF JSON"),
    ]:
        path.write_text(text)
        with pytest.raises(MvptError, match=words) as e:
            load_scene(str(path))
        assert str(e.value).startswith(str(path)) and "\n" not in str(e.value)


def test_missing_buffer_file(tmp_path):
    b = GltfBuilder()
    p, n, i = box()
    b.scene([b.node(name="box", mesh=b.mesh(p, i, n))])
    path = b.save(tmp_path / "split.gltf", external_bin=True)
    (bin_file,) = tmp_path.glob("*.bin")
    assert load_scene(str(path)).scene.shapes()
    bin_file.unlink()
    with pytest.raises(MvptError, match=f"needs file '{bin_file.name}', which does not exist"):
        load_scene(str(path))


def test_unknown_extension_is_a_warning_said_once(tmp_path, capsys):
    b = GltfBuilder()
    b.use("EXT_made_up")
    b.doc["extensionsRequired"] = ["EXT_made_up"]
    p, n, i = box()
    mat = b.material(name="odd", extensions={"EXT_made_up": {}}, emissiveFactor=[1, 1, 1])
    b.scene(
        [
            b.node(name="a", mesh=b.mesh(p, i, n, material=mat), extensions={"EXT_made_up": {}}),
            b.node(name="b", mesh=b.mesh(p, i, n, material=mat), translation=[2, 0, 0]),
            b.node(name="cam", camera=b.camera(0.8), translation=[0, 0, 4]),
        ]
    )
    path = b.save(tmp_path / "odd.gltf")
    render(path, spp=1, resolution=(4, 4))
    err = capsys.readouterr().err
    assert err.count("mvpt: warning:") == 3, err
    assert "extension EXT_made_up not supported (the file requires it): ignored" in err
    assert "/a: node extension EXT_made_up not supported" in err
    assert err.count("material extension EXT_made_up") == 1


def test_job_options_for_gltf(tmp_path):
    from typer.testing import CliRunner

    from mvpt.cli import app
    from mvpt.job import load_job

    job_file = tmp_path / "job.toml"
    job_file.write_text('scene = "shot.glb"\nenvmap = "sky.exr"\nanimation_name = "walk"\n')
    (tmp_path / "shot.glb").write_bytes(b"")
    job = load_job(job_file)
    assert job.envmap == str(tmp_path / "sky.exr") and job.animation_name == "walk"
    assert job.scene_stem == "shot"
    result = CliRunner().invoke(app, ["render", "--help"])
    assert "--envmap FILE.exr" in result.output and "--animation NAME" in result.output
    bad = CliRunner().invoke(app, ["render", "--scene", "cornell-box", "--animation", "x"])
    assert bad.exit_code == 2 and "has no named animations" in bad.output
