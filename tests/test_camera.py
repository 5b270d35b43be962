"""The camera model matches Mitsuba's sensors; the film Jacobian matches finite differences."""

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from mvpt.camera import CameraArray, sensor_dict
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


@pytest.mark.parametrize("k", [0, 1])
def test_primary_rays_match_mitsuba_sensor(k):
    cams = CameraArray(OBSERVERS)
    obs = OBSERVERS[k]
    sensor = mi.load_dict(sensor_dict(obs))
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


def _random_pair(rng):
    """Two observers looking at the origin from random places, pinhole or thin lens."""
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
    return obs


@pytest.mark.parametrize("seed", range(6))
def test_shift_jacobian_matches_finite_differences(seed):
    """|d x_k / d x_l| of the implemented shift equals g_k / g_l (camera.film_density).

    The shift: from observer l's film point x_l and lens sample u, trace to a
    plane through the origin (normal n), hit y, project y onto k with the same u.
    The determinant of the 2x2 Jacobian is measured by central differences.
    """
    rng = np.random.default_rng(seed)
    obs = _random_pair(rng)
    cams = CameraArray(obs)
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
