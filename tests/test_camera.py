"""The camera model matches Mitsuba's sensors; the film Jacobian matches finite differences."""

import math
from dataclasses import replace

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from mvpt.camera import CameraArray, sensor_dict
from mvpt.errors import MvptError
from mvpt.observers import Observer

OBSERVERS = [
    Observer("pin", (0.1, 0.2, 3.9), (0, 0, 0), (0, 1, 0), fov=40, width=64, height=48),
    Observer(
        "lens",
        (0.5, 0.2, 3.0),
        (0.1, 0, 0),
        (0, 1, 0.1),
        fov=60,
        width=32,
        height=50,
        aperture_radius=0.05,
        focus_distance=3.2,
    ),
]


#: Off-axis: the principal points off the film centre (the pinhole's by fractions
#: of a pixel; the thin lens's by whole pixels, which a crop window reproduces).
SHIFTED = [
    replace(OBSERVERS[0], name="pin-shifted", principal_point=(40.3, 17.8)),
    replace(OBSERVERS[1], name="lens-shifted", principal_point=(9.0, 31.0)),
]


def _check_rays(cams, k, obs, sensor):
    """Our rays of observer k against a Mitsuba sensor's through the same film and lens samples."""
    rng = np.random.default_rng(1)
    uv, lu = rng.random((500, 2)), rng.random((500, 2))
    film = mi.Point2f(uv[:, 0] * obs.width, uv[:, 1] * obs.height)
    lens = mi.Point2f(lu[:, 0], lu[:, 1])
    ray = cams.sample_ray(mi.UInt32(k), film, lens)
    ref, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(uv[:, 0], uv[:, 1]), lens)
    assert np.abs(np.array(ray.d) - np.array(ref.d)).max() < 1e-5
    assert np.abs(np.array(ray.o) - np.array(ref.o)).max() < 1e-5
    # Projection inverts the ray: a point along it lands on the film point it came from.
    proj = cams.project(mi.UInt32(k), ray.o + ray.d * 2.5, lens)
    assert dr.all(proj.valid)
    assert np.abs(np.array(proj.film) - np.array(film)).max() < 1e-3


@pytest.mark.parametrize("k", [0, 1])
def test_primary_rays_match_mitsuba_sensor(k):
    _check_rays(CameraArray(OBSERVERS), k, OBSERVERS[k], mi.load_dict(sensor_dict(OBSERVERS[k])))


def test_shifted_rays_match_mitsuba_principal_point_offset():
    """sensor_dict's principal_point_offset_x/y: Mitsuba's shifted perspective
    camera gives our off-axis rays (an array mixing shifted and centred observers)."""
    cams = CameraArray([OBSERVERS[0], SHIFTED[0]])
    assert cams.shifted
    d = sensor_dict(SHIFTED[0])
    assert d["principal_point_offset_x"] != 0 and d["principal_point_offset_y"] != 0
    _check_rays(cams, 1, SHIFTED[0], mi.load_dict(d))
    _check_rays(cams, 0, OBSERVERS[0], mi.load_dict(sensor_dict(OBSERVERS[0])))


def _cropped_sensor(obs: Observer):
    """A Mitsuba sensor of a centred film, larger than ``obs``'s, whose crop window is
    ``obs``'s film with the optical axis at obs.principal_point (whole pixels): the
    off-axis camera without Mitsuba's principal point offset (which its thinlens lacks)."""
    px, py = (int(round(c)) for c in obs.principal_point)
    assert (px, py) == obs.principal_point
    full_w, full_h = 2 * max(px, obs.width - px), 2 * max(py, obs.height - py)
    d = sensor_dict(replace(obs, principal_point=None))
    d["fov"] = 2 * math.degrees(math.atan(obs.tan_half_fov * full_w / obs.width))
    d["film"].update(
        width=full_w,
        height=full_h,
        crop_offset_x=full_w // 2 - px,
        crop_offset_y=full_h // 2 - py,
        crop_width=obs.width,
        crop_height=obs.height,
    )
    return mi.load_dict(d)


@pytest.mark.parametrize("k", [0, 1])
def test_shifted_rays_match_a_mitsuba_crop_window(k):
    """Off-axis pinhole and thin lens against Mitsuba's perspective and thinlens
    sensors, as crop windows of a larger centred film."""
    obs = replace(SHIFTED[k], principal_point=(9.0, 31.0))
    _check_rays(CameraArray([obs]), 0, obs, _cropped_sensor(obs))


def test_shifted_thin_lens_has_no_mitsuba_sensor():
    with pytest.raises(MvptError, match="no principal point offset"):
        sensor_dict(SHIFTED[1])


def _random_pair(rng, shifted=False):
    """Two observers looking at the origin from random places, pinhole or thin lens;
    ``shifted``: off-axis, principal points in the film's middle 40 % (the views overlap)."""
    obs = []
    for i in range(2):
        d = rng.normal(size=3)
        d[2] = abs(d[2]) + 1.0
        origin = 3.5 * d / np.linalg.norm(d)
        target = rng.normal(scale=0.1, size=3)
        lens = rng.random() < 0.6
        obs.append(
            Observer(
                f"o{i}",
                tuple(origin),
                tuple(target),
                (0.0, 1.0, 0.0),
                fov=float(rng.uniform(25, 70)),
                width=int(rng.integers(24, 90)),
                height=int(rng.integers(24, 90)),
                aperture_radius=float(rng.uniform(0.02, 0.3)) if lens else 0.0,
                focus_distance=float(rng.uniform(2.0, 5.0)),
            )
        )
        if shifted:
            o = obs[-1]
            pp = tuple(float(rng.uniform(0.3, 0.7) * n) for n in (o.width, o.height))
            obs[-1] = replace(o, principal_point=pp)
    return obs


@pytest.mark.parametrize("shifted", [False, True], ids=["centred", "off-axis"])
@pytest.mark.parametrize("seed", range(6))
def test_shift_jacobian_matches_finite_differences(seed, shifted):
    """|d x_k / d x_l| of the implemented shift equals g_k / g_l (camera.film_density).

    The shift: from observer l's film point x_l and lens sample u, trace to a
    plane through the origin (normal n), hit y, project y onto k with the same u.
    The determinant of the 2x2 Jacobian is measured by central differences.
    """
    rng = np.random.default_rng(seed)
    obs = _random_pair(rng, shifted)
    cams = CameraArray(obs)
    assert cams.shifted == shifted
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    n = n if n[2] > 0 else -n  # plane faces the cameras (which sit at z > 0)
    m = 64
    film = rng.random((m, 2)) * [obs[0].width, obs[0].height] * 0.6 + [
        0.2 * obs[0].width,
        0.2 * obs[0].height,
    ]
    u = rng.random((m, 2))
    normal = mi.Vector3f(*[float(c) for c in n])
    h = 0.02

    def shift(fx, fy):
        lens = mi.Point2f(u[:, 0], u[:, 1])
        ray = cams.sample_ray(mi.UInt32(0), mi.Point2f(fx, fy), lens)
        t = -dr.dot(ray.o, normal) / dr.dot(ray.d, normal)
        y = ray.o + ray.d * t
        return y, cams.project(mi.UInt32(1), y, lens)

    fx, fy = film[:, 0], film[:, 1]
    cols = []
    for dx, dy in ((h, 0), (0, h)):
        _, p_plus = shift(fx + dx, fy + dy)
        _, p_minus = shift(fx - dx, fy - dy)
        cols.append((np.array(p_plus.film) - np.array(p_minus.film)) / (2 * h))
    det = np.abs(cols[0][0] * cols[1][1] - cols[0][1] * cols[1][0])

    lens = mi.Point2f(u[:, 0], u[:, 1])
    y, proj_k = shift(fx, fy)
    proj_l = cams.project(mi.UInt32(0), y, lens)
    g_k = np.array(CameraArray.film_density(proj_k, normal))
    g_l = np.array(CameraArray.film_density(proj_l, normal))
    ok = np.array(proj_k.valid) & np.array(proj_l.valid)
    assert ok.sum() > 10
    rel = np.abs(g_k / g_l - det) / det
    assert np.median(rel[ok]) < 2e-3
    assert rel[ok].max() < 2e-2
    # A wrong Jacobian (the inverse ratio) is far off, so this test can fail.
    assert np.median(np.abs(g_l / g_k - det)[ok] / det[ok]) > 5e-2


def test_edge_groups_cut_the_band_where_film_points_mix():
    """A wider filter's edge band in groups: each row's and each column's first
    and last b pixels, the b x b corners; together the band, nothing else, and
    labels unique over the observers.  A drawn film point (x from the filter in
    the first column, y uniform on its row) stays in its pixel's group."""
    from mvpt.camera import level_edge_groups

    box = Observer("box", (0, 0, 1), (0, 0, 0), fov=40, width=10, height=8)
    gauss = replace(box, name="gauss", pixel_filter="gaussian")  # reach 2: b = 3
    tent = replace(box, name="tent", width=6, height=6, pixel_filter="tent")  # b = 2
    tiny = replace(box, name="tiny", width=5, height=4, pixel_filter="gaussian")
    cams = CameraArray([box, gauss, tent, tiny])
    labels = cams.edge_groups()
    band = []  # pixels within b of an edge, per view, b = 3 (gaussian), 2 (tent)
    for o, b in ((box, 0), (gauss, 3), (tent, 2), (tiny, 3)):
        y, x = np.mgrid[: o.height, : o.width]
        band.append((x < b) | (y < b) | (x >= o.width - b) | (y >= o.height - b))
    assert np.array_equal(labels >= 0, np.concatenate([m.ravel() for m in band]))
    assert cams.edge_groups() is labels and not labels.flags.writeable  # computed once
    assert (labels[:80] == -1).all()  # the box view has no band
    g = labels[80:160].reshape(8, 10)
    assert (g[:3, :3] == g[0, 0]).all() and np.unique(g[:3, :3]).size == 1  # a corner
    assert (g[3, :3] == g[3, 0]).all() and g[3, 0] != g[4, 0] != g[0, 0]  # rows' ends
    assert (g[:3, 3] == g[0, 3]).all() and g[0, 3] != g[0, 4]  # columns' ends
    assert (g[3:5, 3:7] == -1).all()
    t = labels[160:196].reshape(6, 6)
    assert np.unique(t[t >= 0]).size == 4 + 2 * 2 + 2 * 2  # 4 corners, 2 x 2 rows and columns
    assert np.unique(labels[196:]).size == 1  # under 2 b across: one group
    assert not set(g.ravel()) & set(t.ravel()) - {-1}
    counts = np.arange(cams.pixel_total)
    level_edge_groups(counts, labels)
    c = counts[80:160].reshape(8, 10)
    assert (c[:3, :3] == 80 + 2 * 10 + 2).all() and (c[3, :3] == 80 + 3 * 10 + 2).all()
    assert c[3, 4] == 80 + 3 * 10 + 4  # inside: unchanged
