"""Material classification for sharing (mvpt.sharing.materials) and selection formulas."""

import warnings

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from mvpt.sharing.materials import DIFFUSE, GLOSSY, GLOSSY_ROUGHNESS, NONE, MaterialTable, classify
from mvpt.sharing.selection import p_jacobian, p_material

GGX = {"distribution": "ggx", "alpha": 0.2}
CASES = [
    ({"type": "diffuse"}, DIFFUSE),
    ({"type": "roughconductor", **GGX}, GLOSSY),
    ({"type": "roughconductor", "distribution": "beckmann", "alpha": 0.3}, GLOSSY),
    ({"type": "roughplastic", **GGX}, GLOSSY),
    ({"type": "roughdielectric", **GGX}, GLOSSY),
    ({"type": "principled", "roughness": 0.4}, GLOSSY_ROUGHNESS),
    ({"type": "twosided", "bsdf": {"type": "roughconductor", **GGX}}, GLOSSY),
    ({"type": "twosided", "bsdf": {"type": "diffuse"}}, DIFFUSE),
    ({"type": "twosided", "bsdf": {"type": "principled", "roughness": 0.4}}, GLOSSY_ROUGHNESS),
    (
        {
            "type": "blendbsdf",
            "weight": 0.5,
            "a": {"type": "roughconductor", "alpha": 0.05},
            "b": {"type": "diffuse"},
        },
        GLOSSY,
    ),
    ({"type": "conductor"}, NONE),
    ({"type": "dielectric"}, NONE),
    ({"type": "plastic"}, NONE),
    ({"type": "thindielectric"}, NONE),
]


@pytest.mark.parametrize("bsdf,mode", CASES, ids=[c[0]["type"] for c in CASES])
def test_classify(bsdf, mode):
    assert classify(mi.load_dict(bsdf))[0] == mode


def _scene_with(bsdf: dict) -> mi.Scene:
    return mi.load_dict({"type": "scene", "plane": {"type": "rectangle", "bsdf": bsdf}})


def _hit(scene):
    ray = mi.Ray3f(mi.Point3f(0.1, 0.2, 2.0), mi.Vector3f(0, 0, -1))
    return scene.ray_intersect(ray)


@pytest.mark.parametrize(
    "bsdf,alpha",
    [
        ({"type": "roughconductor", **GGX}, 0.2),
        ({"type": "twosided", "bsdf": {"type": "roughplastic", "alpha": 0.3}}, 0.3),
        ({"type": "principled", "roughness": 0.5}, 0.25),
        ({"type": "twosided", "bsdf": {"type": "principled", "roughness": 0.5}}, 0.25),
        (
            {
                "type": "blendbsdf",
                "weight": 0.5,
                "a": {"type": "roughconductor", "alpha": 0.05},
                "b": {"type": "roughconductor", "alpha": 0.4},
            },
            0.05,
        ),
        ({"type": "diffuse"}, None),
    ],
)
def test_lookup_reads_alpha_per_lane(bsdf, alpha):
    scene = _scene_with(bsdf)
    mode, a = MaterialTable(scene).lookup(_hit(scene), True)
    if alpha is None:
        assert mode[0] == DIFFUSE
    else:
        assert mode[0] >= GLOSSY
        assert abs(a[0] - alpha) < 1e-6


def test_delta_and_missed_rays_are_not_shared():
    scene = _scene_with({"type": "conductor"})
    mode, _ = MaterialTable(scene).lookup(_hit(scene), True)
    assert mode[0] == NONE
    miss = scene.ray_intersect(mi.Ray3f(mi.Point3f(0, 0, 2), mi.Vector3f(0, 0, 1)))
    mode, _ = MaterialTable(scene).lookup(miss, True)
    assert mode[0] == NONE


@pytest.mark.parametrize(
    "bsdf, expected",
    [
        ({"type": "diffuse"}, True),
        ({"type": "twosided", "bsdf": {"type": "diffuse"}}, False),
        ({"type": "roughplastic", **GGX}, False),
        ({"type": "conductor"}, True),  # not shareable: no lobe of its own to evaluate
    ],
)
def test_all_view_free(bsdf, expected):
    """The multi-view splat leaves out the members' own lobes only where every
    shareable BSDF is view-free and black from behind (Mitsuba's diffuse;
    twosided diffuse is view-free per side, and its back is not black)."""
    assert MaterialTable(_scene_with(bsdf)).all_view_free is expected


@pytest.mark.parametrize(
    "bsdf, expected",
    [
        ({"type": "diffuse"}, True),
        ({"type": "twosided", "bsdf": {"type": "diffuse"}}, True),
        ({"type": "twosided", "bsdf": {"type": "roughplastic", **GGX}}, False),
        ({"type": "twosided", "bsdf": {"type": "principled"}}, False),
        ({"type": "roughplastic", **GGX}, False),
    ],
)
def test_view_free_per_lane(bsdf, expected):
    scene = _scene_with(bsdf)
    assert MaterialTable(scene).view_free(_hit(scene), True)[0] == expected


def test_unknown_plugin_warns_and_is_not_shared():
    bitmap = {"type": "bitmap", "data": mi.TensorXf(np.full((2, 2, 3), 0.5, dtype=np.float32))}
    scene = _scene_with({"type": "normalmap", "normalmap": bitmap, "bsdf": {"type": "diffuse"}})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        table = MaterialTable(scene)
    assert any("NormalMap" in str(w.message) and "not known" in str(w.message) for w in caught)
    mode, _ = table.lookup(_hit(scene), True)
    assert mode[0] == NONE


def test_selection_probabilities():
    g = mi.Float([1.0, 2.0, 0.5, 0.0])
    p = p_jacobian(mi.Float(1.0), g)
    assert np.allclose(np.array(p), [1.0, 0.5, 0.5, 0.0])
    assert np.allclose(np.array(p_jacobian(g, mi.Float(1.0))), np.array(p))  # symmetric
    # Glossy: (rho_k(w_j) / rho_k(w_k))^(1/alpha); diffuse: 1.
    pm = p_material(mi.Float(0.5), mi.Float(1.0), mi.Float(0.25), mi.UInt32(GLOSSY))
    assert abs(pm[0] - 0.5**4) < 1e-6
    assert p_material(mi.Float(0.5), mi.Float(1.0), mi.Float(0.25), mi.UInt32(DIFFUSE))[0] == 1.0
    assert dr.all(p_material(mi.Float(0.0), mi.Float(1.0), mi.Float(0.1), mi.UInt32(GLOSSY)) == 0)


def _rgb(v: float) -> dict:
    return {"type": "rgb", "value": [v, v, v]}


SHARP = {"alpha": 0.01}
PRINCIPLED_SHARP = {"type": "principled", "roughness": 0.1}


@pytest.mark.parametrize(
    "bsdf,albedo",
    [
        ({"type": "roughconductor", **SHARP}, 0.0),
        ({"type": "roughdielectric", **SHARP}, 0.0),
        ({"type": "twosided", "bsdf": {"type": "roughconductor", **SHARP}}, 0.0),
        ({"type": "roughplastic", **SHARP, "diffuse_reflectance": _rgb(0.6)}, 0.6),
        ({"type": "roughplastic", **SHARP, "diffuse_reflectance": _rgb(0.02)}, 0.02),
        ({**PRINCIPLED_SHARP, "base_color": _rgb(0.8)}, 0.8),
        ({**PRINCIPLED_SHARP, "base_color": _rgb(0.8), "metallic": 0.75}, 0.2),
        ({"type": "twosided", "bsdf": {**PRINCIPLED_SHARP, "base_color": _rgb(0.03)}}, 0.03),
        ({"type": "diffuse", "reflectance": _rgb(0.4)}, 0.4),
    ],
    ids=lambda v: v["type"] if isinstance(v, dict) else str(v),
)
def test_diffuse_albedo_decides_whether_a_sharp_lobe_is_shared(bsdf, albedo):
    """A lobe sharper than the views' spread (times SHARP_SPREAD) is left out
    only where the diffuse albedo is below SHARP_DIFFUSE_LIMIT (all-specular
    lobes: 0), and only with alpha below unshared_alpha; the unshared pixels'
    map (sharp_for_rig) asks for the alphas alone."""
    from mvpt.sharing.materials import SHARP_DIFFUSE_LIMIT

    scene = _scene_with(bsdf)
    table = MaterialTable(scene)
    si = _hit(scene)
    assert float(table.diffuse_albedo(si, True)[0]) == pytest.approx(albedo, rel=1e-5, abs=1e-7)
    mode, alpha = table.lookup(si, True)
    glossy = int(mode[0]) >= GLOSSY
    dark = albedo < SHARP_DIFFUSE_LIMIT
    sharp = table.too_sharp_to_share(si, mode, alpha, mi.Float(0.05), 0.05)
    assert bool(sharp[0]) == (glossy and dark)
    assert bool(table.sharp_for_rig(mode, alpha, mi.Float(0.05), 0.05)[0]) == glossy
    assert not table.too_sharp_to_share(si, mode, alpha, mi.Float(0.005), 0.05)[0]  # views close
    assert not table.too_sharp_to_share(si, mode, alpha, mi.Float(0.05), 0.005)[0]  # limit
