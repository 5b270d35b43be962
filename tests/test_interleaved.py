"""Renders driven in turn, one pass at a time (``render_interleaved``), and the
time accounting that makes them fair: a renderer counts only the time it ran."""

import time
from dataclasses import replace

import mitsuba as mi
import numpy as np
import pytest

from mvpt.integrators import Renderer, render_interleaved, render_job
from mvpt.integrators.schedule import pass_cost, seconds_per_spp
from mvpt.job import RenderSettings
from mvpt.scene.builtin import get_builtin

# Measures time (or starts processes): run alone, not beside other tests (make test).
pytestmark = pytest.mark.timing


def _setup(width=24, height=16):
    builtin = get_builtin("cornell-box")
    scene = mi.load_dict(builtin.build())
    observers = [
        replace(builtin.camera, name="a", width=width, height=height),
        replace(builtin.camera, name="b", origin=(0.1, 0, 3.9), width=width, height=height),
    ]
    return scene, observers


def test_interleaved_spp_renders_equal_the_renders_alone():
    """Interleaving changes no sample: spp-mode renders of both methods, in
    turn with a timed one, equal the renders made alone (up to the order of
    the atomic adds of the splats; one sample of 8 changed moves its pixel
    far more than rtol 1e-5)."""
    scene, observers = _setup()
    jobs = [
        RenderSettings(method="multiview", spp=8, seed=3),
        RenderSettings(method="independent", time=0.3, seed=5),
        RenderSettings(method="independent", spp=6, seed=4),
    ]
    results = render_interleaved(scene, observers, jobs)
    for job, (images, stats) in zip(jobs, results, strict=True):
        if job.time is not None:  # its passes came between the others'
            assert stats["passes"] >= 1 and stats["seconds"] > 0
            continue
        alone, alone_stats = render_job(scene, observers, job)
        assert stats["spp"] == alone_stats["spp"]
        for o in observers:
            np.testing.assert_allclose(images[o.name], alone[o.name], rtol=1e-5, atol=1e-7)


def test_time_budget_counts_only_the_renderers_own_time():
    """A renderer paused between passes does not count the pause: with a
    0.5 s budget and a 0.3 s pause after every pass, it still renders about
    0.5 s of passes (before, the wall clock would have stopped it after one
    or two); ``render_interleaved`` gives each job its own budget."""
    scene, observers = _setup()
    settings = RenderSettings(method="independent", time=0.5, sampler="independent")
    for method in ("independent", "multiview"):  # compile first
        render_job(scene, observers, replace(settings, method=method, time=1e-6))
    renderer = Renderer(scene, observers, settings, None, False, False)
    t0 = time.perf_counter()
    paused = 0.0
    for _ in renderer.passes():
        time.sleep(0.3)
        paused += 0.3
    wall = time.perf_counter() - t0
    # A renderer that counted the pauses would stop after one or two passes.
    assert renderer.stats["passes"] >= 3
    # (Its last pass may overrun under load, sized at an earlier pass's speed:
    # 0.76 s and 1.36 s seen on a busy machine, in the whole suite.)
    assert 0.4 < renderer.seconds < 2.0
    assert abs(wall - paused - renderer.seconds) < 0.1

    jobs = [replace(settings, time=0.4), replace(settings, method="multiview", time=0.4)]
    t0 = time.perf_counter()
    results = render_interleaved(scene, observers, jobs)
    wall = time.perf_counter() - t0
    seconds = [stats["seconds"] for _, stats in results]
    # Each job renders about its own 0.4 s: one that counted the other's time
    # too would stop near 0.2 s.  (Above: a pass of a size not seen before
    # compiles its kernels inside the budget, the sampler's sample count being
    # a literal in them; 1.85 s seen for the fused multi-view kernel in a clean
    # clone whose kernel cache had not seen that pass size.)
    assert all(0.3 < s < 3.0 for s in seconds), seconds
    assert sum(seconds) <= wall + 0.05


def test_time_mode_speed_leaves_out_the_first_pass():
    """The pass-size estimate is the seconds per spp of the passes after the
    first (which compiles), over all of them, not the latest pass alone."""
    assert seconds_per_spp([4], [2.0]) == 0.5
    assert seconds_per_spp([4, 4, 8], [9.0, 1.0, 1.4]) == 2.4 / 12


def test_pass_cost_splits_the_fixed_cost_from_the_cost_per_spp():
    """t = a + b n fitted over the passes after the first: passes of 4, 8 and 16
    spp taking 0.6, 0.7 and 0.9 s are a = 0.5 s fixed and b = 0.025 s per spp;
    one size alone gives no fixed cost; a fit that is not a cost falls back."""
    a, b = pass_cost([4, 4, 8, 16], [9.0, 0.6, 0.7, 0.9])
    assert abs(a - 0.5) < 1e-9 and abs(b - 0.025) < 1e-9
    assert pass_cost([4, 4], [9.0, 1.0]) == (0.0, 0.25)
    assert pass_cost([4, 4, 8], [9.0, 1.0, 0.5])[0] == 0.0  # slower small pass: b < 0


def test_time_mode_grows_passes_past_a_large_fixed_cost():
    """A pass's fixed cost a stays below FIXED_COST_SHARE of it: with a = 0.5 s
    and b = 0.01 s per spp the passes grow towards 9 a / b = 450 spp (capped
    at MAX_PASS_SPP, at most doubling a pass) even where a quarter of the
    budget would fit fewer; without a fixed cost they fit a quarter of the
    budget; the last pass is cut to the time left at the slower of the fit
    and the last pass's own cost per spp."""
    from mvpt.integrators.schedule import MAX_PASS_SPP, Schedule

    settings = RenderSettings(method="independent", time=8.0).validate()
    sched = Schedule(settings, [], False)
    sched.configure(False, False, None, None)
    sched.grow(2, (0.0, 0.01))
    assert sched.time_pass_spp == 8  # the pass of two sizes
    sched.grow(3, (0.0, 0.01))
    assert sched.time_pass_spp == 16  # towards 8 s / 4 / 0.01 = 200, doubling
    for passes in range(4, 10):
        sched.grow(passes, (0.0, 0.01))
    assert sched.time_pass_spp == 200
    for passes in range(10, 14):
        sched.grow(passes, (0.5, 0.01))
    assert sched.time_pass_spp == MAX_PASS_SPP
    # 3 s left: (0.95 * 3 - 0.5) / 0.01 = 234.99 spp; a last pass of 100 spp that
    # took 1.5 s (b = 0.01) cuts it to the same, one that took 2.5 s to 117.
    assert sched.fit_time_pass(256, 3.0, (0.5, 0.01), (100, 1.5)) == 234
    assert sched.fit_time_pass(256, 3.0, (0.5, 0.01), (100, 2.5)) == 117
    # Not even 1 spp fits (0.5 + 4 s a spp): a pass of 1 spp where it ends
    # nearer the budget than stopping (4.5 s against 3 s left), none where not.
    assert sched.fit_time_pass(256, 3.0, (0.5, 4.0)) == 1
    assert sched.fit_time_pass(256, 2.0, (0.5, 4.0)) == 0


def test_time_mode_first_passes_fit_large_jobs():
    """The first passes of a time-budget render cost at most FIRST_PASS_PATHS
    independent paths (at least 1 spp): 16 views of 256 x 256 keep 4 spp a pass
    with the independent method and start at 1 with the multi-view one, 100
    views of 256 x 256 (the default film) start at 1 spp; then the passes grow
    as before."""
    from mvpt.integrators.schedule import FIRST_PASS_PATHS, Schedule, first_pass_spp
    from mvpt.observers import Observer

    assert first_pass_spp(16 * 256 * 256) == 4
    assert first_pass_spp(100 * 256 * 256) == 1
    assert first_pass_spp(FIRST_PASS_PATHS // 2) == 2
    # A multi-view path of 16 views counts as 2.5 paths: 16 views of 256 x 256 start at 1 spp.
    assert first_pass_spp(16 * 256 * 256, 2.5) == 1
    views16 = [Observer(f"v{i}", (0.0, 0.0, 0.0), (0.0, 0.0, -1.0)) for i in range(16)]
    for method, spp in (("multiview", 1), ("independent", 4)):
        s = RenderSettings(method=method, time=10.0).validate()
        assert Schedule(s, views16, False).spp_pass == spp
    settings = RenderSettings(method="multiview", time=30.0).validate()
    views = [Observer(f"v{i}", (0.0, 0.0, 0.0), (0.0, 0.0, -1.0)) for i in range(100)]
    sched = Schedule(settings, views, False)
    sched.configure(False, False, None, None)
    assert sched.pass_spp(0) == sched.pass_spp(1) == 1
    sched.grow(2, (0.0, 1.0))
    assert sched.pass_spp(2) == 2


def test_interleaved_motion_renders_equal_the_renders_alone():
    """Each job of an animated scene poses the geometry at its own step times
    (one binding each): in turn they give what they give alone, and the
    scene is put back as loaded."""
    from mvpt.observers import parse_rig

    builtin = get_builtin("cornell-moving-cubes")
    scene = mi.load_dict(builtin.build())
    base = replace(builtin.camera, width=16, height=16)
    observers = parse_rig("frames:3:3:2", base)
    before = np.array(mi.traverse(scene)[_first_mesh_positions(scene)])
    jobs = [
        RenderSettings(method="multiview", spp=4, seed=1, sampler="independent"),
        RenderSettings(method="independent", spp=4, seed=2, sampler="independent"),
    ]
    results = render_interleaved(scene, observers, jobs, animation=builtin.animation())
    assert np.array_equal(np.array(mi.traverse(scene)[_first_mesh_positions(scene)]), before)
    for job, (images, _) in zip(jobs, results, strict=True):
        alone, _ = render_job(scene, observers, job, animation=builtin.animation())
        for o in observers:
            np.testing.assert_allclose(images[o.name], alone[o.name], rtol=1e-5, atol=1e-7)


def _first_mesh_positions(scene) -> str:
    return next(k for k in mi.traverse(scene).keys() if k.endswith("vertex_positions"))


def test_halves_in_turn_are_two_seeds_each():
    """The demo's comparison: each job as two half renders (seeds s, s + 1),
    all four in turn; the image is their mean, the RMSE estimate their
    difference, the spp and seconds their sums."""
    from mvpt.api import render_halves_in_turn
    from mvpt.job import Job

    job = Job(scene="cornell-box", rig="stereo:0.065", resolution=(16, 16))
    job.settings.quiet = True
    job.settings.method = "multiview"
    other = replace(job, settings=replace(job.settings, method="independent"))
    multiview, independent = render_halves_in_turn([job, other], 0.6)
    for result, method in ((multiview, "multiview"), (independent, "independent")):
        a, b = result.stats["halves"]
        assert a["method"] == b["method"] == method and (a["seed"], b["seed"]) == (0, 1)
        # (Each half has 0.3 s; the first pass, which may compile, can overrun it.)
        assert result.stats["seconds"] == a["seconds"] + b["seconds"] > 0.4
        for o in result.observers:
            assert result.stats["spp"][o.name] == a["spp"][o.name] + b["spp"][o.name]
            assert result.stats["rmse_estimate"][o.name] > 0
            assert np.isfinite(result.images[o.name]).all()
