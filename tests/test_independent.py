"""The independent path tracer agrees with Mitsuba's own ``path`` integrator.

Both are rendered R times with independent seeds at 64x64; the per-view means
and the 4x4 block means must agree within the standard error measured from the
runs.  A deliberately broken variant of ours (emission found by BSDF sampling
added without its MIS weight, i.e. direct light counted twice) fails the same
check, so the check has teeth.
"""

from dataclasses import replace

import mitsuba as mi
import numpy as np
import pytest
from mcstats import block_means, chi2_limit, chi2_per_dof, zscores

from mvpt.camera import sensor_dict
from mvpt.integrators import render_job
from mvpt.integrators.pathcore import PathSettings
from mvpt.job import RenderSettings
from mvpt.scene.builtin import get_builtin

RUNS = 10
SPP = 36  # multijitter stratifies 6 x 6 exactly


def _ours(scene, obs, seed, broken=None):
    settings = RenderSettings(
        method="independent", spp=SPP, seed=seed, sampler="multijitter", max_depth=8
    )
    path = PathSettings(max_depth=8, broken=broken)
    images, _ = render_job(scene, [obs], settings, path=path)
    return images[obs.name]


def _check(runs, ref_runs):
    """(max |z| of the view means, chi2 per dof of 4x4 block means, its limit)."""
    zv = zscores(runs.mean(axis=(1, 2)), ref_runs.mean(axis=(1, 2)))
    blocks = np.stack([block_means(r, 4) for r in runs])
    ref_blocks = np.stack([block_means(r, 4) for r in ref_runs])
    zb = zscores(blocks, ref_blocks)
    return float(np.abs(zv).max()), chi2_per_dof(zb), chi2_limit(zb.size, RUNS)


@pytest.mark.parametrize("name", ["cornell-box", "cornell-glossy"])
def test_matches_mitsuba_path(name):
    builtin = get_builtin(name)
    scene = mi.load_dict(builtin.build())
    obs = replace(builtin.camera, width=64, height=64)
    integrator = mi.load_dict({"type": "path", "max_depth": 8})
    sensor = mi.load_dict(sensor_dict(obs, SPP, "multijitter"))
    ref = np.stack(
        [
            np.array(mi.render(scene, sensor=sensor, integrator=integrator, seed=1000 + s))
            for s in range(RUNS)
        ]
    )
    ours = np.stack([_ours(scene, obs, s) for s in range(RUNS)])
    z_view, chi2, limit = _check(ours, ref)
    assert z_view < 4.0, f"view mean differs from Mitsuba by {z_view:.1f} sigma"
    assert chi2 < limit, f"block means: chi2/dof {chi2:.2f} >= {limit:.2f}"

    broken = np.stack([_ours(scene, obs, s, broken="no-bsdf-mis") for s in range(RUNS)])
    z_view_b, chi2_b, _ = _check(broken, ref)
    assert z_view_b > 8.0 and chi2_b > limit, (
        f"broken estimator not detected: z {z_view_b:.1f}, chi2 {chi2_b:.2f}"
    )


def test_deterministic_for_a_seed():
    builtin = get_builtin("cornell-box")
    scene = mi.load_dict(builtin.build())
    obs = replace(builtin.camera, width=32, height=24)
    a, b, c = (_ours(scene, obs, seed) for seed in (3, 3, 4))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.timing
def test_time_budget_renders_whole_passes():
    builtin = get_builtin("cornell-box")
    scene = mi.load_dict(builtin.build())
    obs = replace(builtin.camera, width=32, height=32)
    settings = RenderSettings(method="independent", time=2.0, sampler="independent")
    # Compile first, and a budget of 2 s: in the whole suite on a busy machine
    # a first pass once took most of a 1 s budget (compiled or not), and the
    # render stopped after it.
    render_job(scene, [obs], replace(settings, time=1e-6))
    images, stats = render_job(scene, [obs], settings)
    # Two passes of 4 spp, then passes as large as fit in 1/4 of the budget,
    # the last one cut to the time left.
    passes = stats["pass_spp"]
    assert len(passes) == stats["passes"] >= 2 and passes[0] == 4 and 1 <= passes[1] <= 4
    grown = stats["time_pass_spp"]
    assert grown >= 4
    assert all(1 <= n <= grown for n in passes[2:])
    assert stats["spp"][obs.name] == sum(passes)
    assert np.isfinite(images[obs.name]).all() and images[obs.name].mean() > 0


@pytest.mark.parametrize("method", ["independent", "multiview"])
def test_odd_sizes_and_partial_chunks(method):
    """Wavefronts that are not a multiple of the SIMD width, split into uneven chunks."""
    builtin = get_builtin("cornell-box")
    scene = mi.load_dict(builtin.build())
    observers = [
        replace(builtin.camera, name="a", width=33, height=17),
        replace(
            builtin.camera, name="b", origin=(0.1, 0, 3.9), target=(0.1, 0, 0), width=7, height=5
        ),
    ]
    settings = RenderSettings(method=method, spp=1, sampler="independent", wavefront_size=1031 * 2)
    images, stats = render_job(scene, observers, settings)
    assert stats["paths"] == 33 * 17 + 7 * 5
    assert images["a"].shape == (17, 33, 3) and images["b"].shape == (5, 7, 3)
    assert np.isfinite(images["a"]).all() and images["a"].mean() > 0


def test_film_points_are_stratified_over_the_passes_of_a_half():
    """Static passes take their film points from one sequence per half film
    where the halves must be independent (the control variate), from one
    sequence for the whole render otherwise: two passes of 8 spp on one
    sequence put a pixel's 16 points one in each cell of the 4 x 4 grid (a
    sampler seeded per pass stratifies each pass alone)."""
    from mvpt.integrators import Renderer

    builtin = get_builtin("cornell-box")
    scene = mi.load_dict(builtin.build())
    obs = [replace(builtin.camera, name=f"v{i}", width=16, height=8) for i in range(2)]
    one = Renderer(
        scene, obs, RenderSettings(method="independent", spp=16, time=1.0), None, False, False
    )
    assert len({one.schedule.film_sequence(p) for p in range(4)}) == 1
    one.halves[0].add_samples(8)  # pass 0 went to half a: pass 1 goes on from point 8
    assert one.schedule.film_sequence_start(one.halves[1], one.halves) == 8
    settings = RenderSettings(method="multiview", spp=16, control_variate=True)
    renderer = Renderer(scene, obs, settings, None, False, False)
    seeds = [renderer.schedule.film_sequence(p) for p in range(4)]
    assert seeds[0] == seeds[2] and seeds[1] == seeds[3] and seeds[0] != seeds[1]

    for per_pixel in (False, True):
        a = _film_points(obs, seeds[0], 0, 11, per_pixel)
        both = np.concatenate([a, _film_points(obs, seeds[0], 8, 12, per_pixel)], axis=1)
        assert _one_per_cell(both)
        # A fresh sequence in each pass (the sampler's way) is not stratified across them.
        fresh = np.concatenate([a, _film_points(obs, seeds[0] + 1, 0, 12, per_pixel)], axis=1)
        assert not _one_per_cell(fresh)
        assert not np.allclose(_film_points(obs, seeds[1], 0, 11, per_pixel), a)


def test_shared_film_pattern_survives_a_shift_between_views():
    """With one pattern for all the pixels of a view, the points of view j that a
    translation by a fraction of a pixel maps into a pixel are exactly its n
    points, a shifted copy of the pattern; with one pattern per pixel the count
    varies (the noise the multi-view method's splats carry at a light border)."""
    builtin = get_builtin("cornell-box")
    obs = [replace(builtin.camera, name=f"v{i}", width=16, height=8) for i in range(2)]
    counts = {}
    for per_pixel in (False, True):
        u = _film_points(obs, 1234, 0, 5, per_pixel)  # (pixels, 8, 2), pixel-local
        view = u[: 16 * 8].reshape(8, 16, 8, 2)
        assert np.allclose(view[0, 0], view[3, 7]) != per_pixel
        assert not np.allclose(u[0], u[16 * 8])  # the other view has its own pattern
        y, x = np.mgrid[0:8, 0:16]
        film = np.stack([x[..., None] + view[..., 0], y[..., None] + view[..., 1]], -1)
        moved = film + np.array([0.37, 0.71])
        q = np.floor(moved).astype(int)
        inner = (q[..., 0] >= 1) & (q[..., 0] < 15) & (q[..., 1] >= 1) & (q[..., 1] < 7)
        hits = np.zeros((8, 16), dtype=int)
        np.add.at(hits, (q[..., 1][inner], q[..., 0][inner]), 1)
        counts[per_pixel] = hits[1:7, 1:15]
    assert (counts[False] == 8).all()
    assert counts[True].std() > 0.3


def test_shared_film_pattern_is_uniform_over_its_random_shift():
    """One pattern for all pixels is unbiased only through its random shift:
    over 4096 streams (each its own shift), sample j of a pixel is uniform."""
    import drjit as dr

    from mvpt.integrators.wavefront import stratified_offsets

    streams = 4096
    stream = dr.arange(mi.UInt32, streams)
    for j in (0, 5):
        u = stratified_offsets(mi.UInt32(7), stream, mi.UInt32(j), 99, per_pixel=False, bits=3)
        x, y = np.array(u.x), np.array(u.y)
        regions = ((x < 0.37, 0.37), (x + 0.4 * y < 0.5, 0.3), ((x < 0.3) & (y < 0.7), 0.21))
        for inside, area in regions:
            z = (inside.mean() - area) / np.sqrt(area * (1 - area) / streams)
            assert abs(z) < 4.5, (j, area, z)


def _film_points(obs, sequence_seed, first, pass_seed, per_pixel, spp=8):
    """The pixel-local film points of a static pass, (pixels, spp, 2)."""
    from mvpt.camera import CameraArray
    from mvpt.integrators.wavefront import make_sampler, native_samples

    cameras = CameraArray(obs)
    total = cameras.pixel_total * spp
    sampler = make_sampler("multijitter", spp)
    strata = (sequence_seed, first, per_pixel)
    s = native_samples(cameras, sampler, spp, 0, total, pass_seed, strata)
    assert np.array_equal(np.array(s.pixel), np.repeat(np.arange(cameras.pixel_total), spp))
    u = np.stack([np.array(s.film.x), np.array(s.film.y)], -1) % 1.0
    return u.reshape(cameras.pixel_total, spp, 2)


def _one_per_cell(u: np.ndarray) -> bool:
    """Whether each pixel's 16 points lie one in each cell of the 4 x 4 grid."""
    cells = (u[..., 0] * 4).astype(int) * 4 + (u[..., 1] * 4).astype(int)
    return bool((np.sort(cells, axis=1) == np.arange(16)).all())


def test_every_method_of_a_job_has_its_renderer():
    """The job files' method names and the renderer's registry agree, and the
    side estimators implement their protocol (mvpt.integrators.side)."""
    from mvpt.integrators.methods import METHODS as REGISTRY
    from mvpt.integrators.seen_emission import SeenEmission
    from mvpt.integrators.side import SideEstimator
    from mvpt.integrators.unshared import UnsharedPaths
    from mvpt.job import METHODS

    assert set(REGISTRY) == set(METHODS) - {"auto"}  # (auto: resolved for the rig)
    for side in (SeenEmission, UnsharedPaths):
        for name in ("key", "plan", "render_pass", "add_to", "summary", "nonfinite_count"):
            assert hasattr(side, name), (side.__name__, name)
            assert hasattr(SideEstimator, name) or name in SideEstimator.__annotations__
