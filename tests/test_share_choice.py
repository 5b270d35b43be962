"""The share choice (mvpt.integrators.choice): time-budget multi-view renders
choose, from pilots of their own, between sharing and the independent method.

Right on two clear cases (a diffuse grid shares; views that see nothing of
each other's do not), recorded in stats.json with its figures and in the
checkpoint (a resumed render reuses it), and unbiased whichever is chosen.
"""

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from mcstats import compare_views
from scenes import builtin_views

from mvpt import api
from mvpt.integrators import choice as choice_module
from mvpt.integrators import render_job
from mvpt.job import Job, RenderSettings
from mvpt.observers import Observer, parse_rig

# Measures time (or starts processes): run alone, not beside other tests (make test).
pytestmark = pytest.mark.timing


def _settings(**kw) -> RenderSettings:
    kw.setdefault("share_choice", "measured")
    return RenderSettings(method="multiview", quiet=True, **kw).validate()


@pytest.fixture
def no_cap(monkeypatch):
    """Both pilots whatever their share of these short budgets (PILOT_CAP): on a
    cold kernel cache the first pilot's compile alone can take a third of it."""
    monkeypatch.setattr(choice_module, "PILOT_CAP", float("inf"))


def test_diffuse_grid_shares(no_cap):
    scene, observers = builtin_views("cornell-box", "grid:3x3:0.05", 32)
    _, stats = render_job(scene, observers, _settings(time=3.0))
    chosen = stats["share_choice"]
    assert chosen["chosen"] == "multiview", chosen["reason"]
    for name in ("multiview", "independent"):
        figures = chosen["candidates"][name]
        assert figures["seconds_per_spp"] > 0 and figures["variance"]["linear"] > 0
        assert figures["predicted_mse"]["relative"] > 0
        assert figures["pilot_spp"][:2] == [1, 1]
    assert chosen["pilot_seconds"] > 0
    assert stats["contributions_per_path"] > 1.5  # the final render shared


def _outward_views(n: int = 12, res: int = 32) -> list[Observer]:
    """n views from the box's centre, each along its own direction (a
    Fibonacci sphere), 30 degrees wide: no view sees another's points."""
    views = []
    for i in range(n):
        z = 1 - 2 * (i + 0.5) / n
        r, phi = math.sqrt(1 - z * z), i * math.pi * (3 - math.sqrt(5))
        d = (r * math.cos(phi), z, r * math.sin(phi))
        up = (1.0, 0.0, 0.0) if abs(z) > 0.9 else (0.0, 1.0, 0.0)
        views.append(Observer(f"v{i}", (0.0, 0.0, 0.0), d, up, fov=30.0, width=res, height=res))
    return views


def test_views_that_share_nothing_do_not_share(no_cap):
    """Nothing to share: the same variance per spp, at the multi-view method's
    higher cost (measured 0.50-0.75x the MSE over four seeds)."""
    scene, _ = builtin_views("cornell-box", "single", 8)
    _, stats = render_job(scene, _outward_views(), _settings(time=3.0))
    chosen = stats["share_choice"]
    assert chosen["chosen"] == "independent", chosen["reason"]
    assert "contributions_per_path" not in stats  # the independent method rendered


def test_choice_recorded_and_resumed(no_cap, monkeypatch, tmp_path):
    import mvpt.checkpoint

    job = Job(scene="cornell-box", rig="grid:2x2:0.1", resolution=(16, 16), out=str(tmp_path))
    job = job.with_overrides(
        method="multiview", time=2.0, threads=2, quiet=True, share_choice="measured"
    )
    after_pass = mvpt.checkpoint.Checkpoints.after_pass

    # After the first pass: under load the pilots and two passes can take the
    # whole budget (the render then ends uninterrupted); a first pass is always run.
    def stop_after_one(self, renderer):
        if len(renderer.records) == 1:
            self.stop_requested = True
        return after_pass(self, renderer)

    monkeypatch.setattr(mvpt.checkpoint.Checkpoints, "after_pass", stop_after_one)
    first = api.render(job, checkpoints=True)
    first.save(tmp_path)
    assert first.interrupted
    written = json.loads((tmp_path / "stats.json").read_text())["share_choice"]
    assert written["chosen"] in ("multiview", "independent") and written["reason"]
    assert set(written["candidates"]) == {"multiview", "independent"}
    manifest = json.loads((tmp_path / "checkpoint" / "manifest.json").read_text())
    assert manifest["state"]["share_choice"] == written
    monkeypatch.setattr(mvpt.checkpoint.Checkpoints, "after_pass", after_pass)

    def no_pilot(*args, **kwargs):
        raise AssertionError("a resumed render piloted again")

    monkeypatch.setattr(choice_module, "choose", no_pilot)
    resumed = api.render(replace(job, resume=str(tmp_path)), checkpoints=True)
    assert resumed.stats["share_choice"] == written
    assert resumed.stats["checkpoints"]["resumed_passes"] == 1


def test_pilots_too_long_for_the_budget_share():
    """The independent pilot alone over a third of PILOT_CAP: no multi-view
    pilot, the render shares, stats.json says why."""
    scene, observers = builtin_views("cornell-box", "grid:2x2:0.1", 16)
    _, stats = render_job(scene, observers, _settings(time=0.05))
    chosen = stats["share_choice"]
    assert chosen["chosen"] == "multiview" and list(chosen["candidates"]) == ["independent"]
    assert "no choice" in chosen["reason"] and stats["contributions_per_path"] > 1


def test_always_and_spp_mode_do_not_measure():
    scene, observers = builtin_views("cornell-box", "grid:2x2:0.1", 8)
    for s in (_settings(time=0.5, share_choice="always"), _settings(spp=2)):
        _, stats = render_job(scene, observers, s)
        assert "share_choice" not in stats and stats["contributions_per_path"] > 1


def _reference(scene, observers):
    """Seed -> an independent spp-mode render (the unbiasedness tests' reference)."""

    def reference(seed):
        ref = replace(_settings(spp=64, seed=100 + seed), method="independent")
        return render_job(scene, observers, ref)[0]

    return reference


def _forced(monkeypatch, chosen: str) -> None:
    """The pilots run, but ``chosen`` wins whatever they measure."""
    monkeypatch.setattr(choice_module, "_pick", lambda scores: chosen)


def _runs(observers, render, runs: int) -> list[np.ndarray]:
    """Per view, the (runs, H, W, 3) stack of ``render(seed)``'s images."""
    images = [render(seed) for seed in range(runs)]
    return [np.stack([m[o.name] for m in images]) for o in observers]


@pytest.mark.slow
@pytest.mark.parametrize("chosen", ["multiview", "independent"])
def test_choice_unbiased(no_cap, monkeypatch, chosen):
    """R time-budget renders, the pilots run and the choice forced each way,
    against R independent renders (spp mode): view means and 4x4 blocks
    within their limits."""
    _forced(monkeypatch, chosen)
    scene, observers = builtin_views("cornell-box", "grid:2x2:0.1", 16)
    runs = 8

    def measured(seed):
        images, stats = render_job(scene, observers, _settings(time=0.8, seed=seed))
        assert stats["share_choice"]["chosen"] == chosen
        return images

    reference = _runs(observers, _reference(scene, observers), runs)
    z_max, chi2, limit = compare_views(_runs(observers, measured, runs), reference, runs)
    assert z_max < 4.0 and chi2 < limit, (z_max, chi2, limit)


@pytest.mark.slow
def test_choice_per_pixel_from_the_final_samples_is_biased():
    """The broken twin: each pixel from the method whose two halves differ
    less there (a choice from the image's own samples) fails the same test."""
    scene, observers = builtin_views("cornell-box", "grid:2x2:0.1", 16)
    runs = 8

    def per_pixel(seed):
        halves = {}
        for method in ("multiview", "independent"):
            s = replace(_settings(spp=4), method=method)
            halves[method] = [
                render_job(scene, observers, replace(s, seed=2 * seed + h))[0] for h in range(2)
            ]
        out = {}
        for o in observers:
            (a, b), (c, d) = ([h[o.name] for h in halves[m]] for m in halves)
            mv_better = (np.abs(a - b).sum(-1) < np.abs(c - d).sum(-1))[..., None]
            out[o.name] = np.where(mv_better, (a + b) / 2, (c + d) / 2)
        return out

    reference = _runs(observers, _reference(scene, observers), runs)
    z_max, chi2, limit = compare_views(_runs(observers, per_pixel, runs), reference, runs)
    assert z_max > 4.0 or chi2 > limit, (z_max, chi2, limit)


def test_equal_time_counts_the_pilots(no_cap, monkeypatch):
    """mvpt compare's driver (warm-up, then the jobs in turn): the measured
    job's clock starts at its pilots' seconds (they are in its budget and in
    its seconds), and it stops at its budget like the others."""
    from mvpt.compare.equal_time import race
    from mvpt.integrators.renderer import Renderer

    started = []
    passes = Renderer.passes

    def recorded(self, progress=False):
        if self.share_choice is not None:
            started.append(self.seconds)
        yield from passes(self, progress)

    monkeypatch.setattr(Renderer, "passes", recorded)
    scene, observers = builtin_views("cornell-box", "grid:2x2:0.1", 16)
    jobs = [_settings(time=1.5), replace(_settings(time=1.5), method="independent")]
    measured, independent = race(scene, observers, jobs)
    pilots = measured.stats["share_choice"]["pilot_seconds"]
    assert started[-1] == pilots > 0  # (started[0]: the warm-up's)
    assert abs(measured.seconds - independent.seconds) < 0.5, (measured.seconds, pilots)


def test_on_workers_it_shares_and_says_so_once(monkeypatch, capsys):
    """Passes on Ray workers: no pilots, the multi-view method as set, one warning line."""
    monkeypatch.setattr(choice_module, "_warned", set())
    made = []

    class Made:
        share_choice = None

    def make(settings, views):
        made.append(settings)
        return Made()

    observers = [Observer(f"v{i}", (0.1 * i, 0.0, 4.0), (0.0, 0.0, 0.0)) for i in range(2)]
    for _ in range(2):
        r = choice_module.chosen_renderer(make, _settings(time=1.0), observers, workers=True)
        assert r.share_choice.chosen == "multiview" and "workers" in r.share_choice.reason
    assert [s.method for s in made] == ["multiview", "multiview"]
    assert capsys.readouterr().err.count("mvpt: warning: share_choice measured") == 1


def test_spread_views_render_independently(capsys):
    """share_choice spread (the default): a sphere of 32 views (axes about 34
    degrees apart) renders with the independent method, no pilot; a grid shares;
    stats.json says why."""
    scene, observers = builtin_views("cornell-box", "grid:2x2:0.1", 16)
    sphere = parse_rig("sphere:32", observers[0], target=(0.0, 0.0, 0.0))
    assert choice_module.axis_spread(sphere) == pytest.approx(34.25, abs=0.5)
    assert choice_module.axis_spread(observers) == 0.0
    default = RenderSettings(method="multiview", quiet=True, time=0.3).validate()
    assert default.share_choice == "spread"
    _, stats = render_job(scene, sphere, default)
    chosen = stats["share_choice"]
    assert chosen["chosen"] == "independent" and "34.3 degrees" in chosen["reason"]
    assert chosen["pilot_seconds"] == 0 and "candidate_shifts" not in stats  # (not shared)
    _, stats = render_job(scene, observers, default)
    assert stats["share_choice"]["chosen"] == "multiview"
    assert stats["contributions_per_path"] > 1
    _, stats = render_job(scene, sphere, replace(default, time=None, spp=1))
    assert "share_choice" not in stats and stats["contributions_per_path"] > 1
    # Said once on the console where not quiet.
    capsys.readouterr()
    render_job(scene, sphere, replace(default, quiet=False, time=0.1))
    assert capsys.readouterr().err.count("mvpt: independent: 32 views") == 1


def test_spread_of_a_rig_of_many_views():
    """A rig of more than MANY_VIEWS views shares only where its axes are within
    SPREAD_MAX_DEGREES_MANY (an array of views), not a hemisphere of 100."""
    _, (camera,) = builtin_views("cornell-box", "single", 8)
    default = RenderSettings(method="multiview", quiet=True, time=1.0).validate()
    hemisphere = parse_rig("hemisphere:100", camera, target=(0.0, 0.0, 0.0))
    quilt = parse_rig("quilt:45", camera, target=(0.0, 0.0, 0.0))
    assert choice_module.axis_spread(hemisphere) == pytest.approx(13.7, abs=0.2)
    chosen = choice_module.by_spread(default, hemisphere)
    assert chosen.chosen == "independent" and chosen.candidates["many_views"]
    assert choice_module.by_spread(default, quilt).chosen == "multiview"
    # The same spread in a rig of few views shares.
    orbit = parse_rig("orbit:8:96", camera, target=(0.0, 0.0, 0.0))
    assert choice_module.axis_spread(orbit) == pytest.approx(13.7, abs=0.1)
    assert choice_module.by_spread(default, orbit).chosen == "multiview"
