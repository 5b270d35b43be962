"""The staged layout's view table (mvpt.sharing.cull) drops only pairs that fail the cheap tests.

The table is exact by construction if every (y, n', lens sample, k) that
passes the cheap tests of mvpt.sharing.shift.shift_to has k in the list of
y's bin: checked here on random points of the whole grid, random normals
and lens samples, for sphere rigs of pinholes, thin lenses, tent filters,
several film sizes and fields of view.  That the renders do not change is
checked in tests/test_multiview.py (the same images with the table on and
off; unbiased on a sphere rig where it culls; a table that drops a view that
sees y is caught).
"""

from dataclasses import replace

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest
from scenes import fibonacci_views

from mvpt.camera import CameraArray
from mvpt.sharing.cull import ViewCull, normal_bin
from mvpt.sharing.shift import shift_to


def _mixed_sphere(n: int, radius: float, target) -> list:
    """A Fibonacci sphere of pinholes, thin lenses, tent and gaussian filters
    of several film sizes, fields of view and near planes."""
    views = fibonacci_views(n, radius, target, 16, fov=40.0)
    out = []
    for i, v in enumerate(views):
        if i % 3 == 1:
            v = replace(v, aperture_radius=0.15 * radius, focus_distance=0.8 * radius)
        if i % 4 == 2:
            v = replace(v, pixel_filter="tent", width=24, height=12, fov=55.0)
        if i % 7 == 5:
            v = replace(v, pixel_filter="gaussian", filter_stddev=0.6, sample_border=False)
        if i % 5 == 3:
            v = replace(v, near_clip=0.3 * radius, fov=25.0, width=9, height=20)
        out.append(v)
    return out


def _listed(cull: ViewCull, b: np.ndarray, K: int) -> np.ndarray:
    """(N, K): is observer k in the list of bin b[i]."""
    out = np.zeros((len(b), K), dtype=bool)
    start = np.array(cull.start)[b]
    count = cull.count_host[b]
    for i in range(len(b)):
        out[i, cull.entries_host[start[i] : start[i] + count[i]]] = True
    return out


def _exact(cameras: CameraArray, y, n, lens) -> np.ndarray:
    """(N, K): the cheap tests of shift_to for points y with normal n (the side
    the native observer sees) and lens samples, to every observer."""
    N, K = len(y), cameras.count
    p = np.repeat(np.arange(N), K)
    k = np.tile(np.arange(K), N)
    si = dr.zeros(mi.SurfaceInteraction3f, N * K)
    si.p = mi.Point3f(*(y[p].T))
    si.n = mi.Normal3f(*(n[p].T))
    si.sh_frame = mi.Frame3f(si.n)
    si.wi = mi.Vector3f(0, 0, 1)  # the native observer is on n's side
    native = mi.UInt32(K)  # no observer is the native one
    lens_u = mi.Point2f(*(lens[p].T))
    sh = shift_to(cameras, si, native, mi.Point2f(0.5), lens_u, mi.UInt32(k), None)
    return np.array(sh.candidate).reshape(N, K)


@pytest.mark.parametrize("n, radius", [(16, 3.0), (40, 1.2)])
def test_the_table_lists_every_observer_that_passes_the_cheap_tests(n, radius):
    rng = np.random.default_rng(n)
    target = np.array([0.1, 0.2, -0.1])
    views = _mixed_sphere(n, radius, tuple(target))
    cameras = CameraArray(views)
    lo, hi = target - 1.0, target + 1.0
    cull = ViewCull(cameras, lo, hi)
    N = 6000
    # Points all over the grid (a few just outside it), any normal, any lens sample.
    y = rng.uniform(lo - 0.02, hi + 0.02, (N, 3))
    n_ = rng.normal(size=(N, 3))
    n_ /= np.linalg.norm(n_, axis=1, keepdims=True)
    lens = rng.random((N, 2))
    exact = _exact(cameras, y, n_, lens)
    b = np.array(cull.bin_of(mi.Point3f(*(y.T)), mi.Vector3f(*(n_.T))))
    listed = _listed(cull, b, n)
    missed = exact & ~listed
    assert not missed.any(), f"{missed.sum()} candidate pairs not listed"
    # And it culls: far fewer listed than all, more than the candidates.
    frac = listed.mean()
    print(f"listed {frac:.3f}, candidates {exact.mean():.3f}")
    assert exact.mean() <= frac < 0.8


def test_normal_bins_cover_the_sphere_evenly():
    rng = np.random.default_rng(1)
    d = rng.normal(size=(60000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    b = np.array(normal_bin(mi.Vector3f(*(d.T))))
    counts = np.bincount(b, minlength=96)
    assert len(counts) == 96 and counts.min() > 0.4 * counts.mean()
