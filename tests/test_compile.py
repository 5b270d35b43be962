"""No compile inside a time budget: a render's passes of any size run the
kernels its first pass compiled.

Dr.Jit compiles a kernel the first time its code is traced; a literal that
changes from pass to pass (a stratified sampler's spp) makes every new pass
size a new kernel, compiled inside the timed budget.  The test records the
kernels (by hash) of one warm-up pass, then of a time-budget render whose
passes grow and whose last one is cut to the time left, and asks that the
second set holds no kernel the first did not.  Its twin, the multijitter
sampler (spp baked in), must show new kernels.
"""

import pytest
from test_multiview import _rig, _scene

from mvpt.compare.equal_time import in_turn, warm_up
from mvpt.job import RenderSettings
from mvpt.kernels import kernel_log


def _kernel_hashes(log) -> dict[str, str]:
    """The JIT kernels of a kernel log: hash -> its IR."""
    return {k["hash"]: f"{k['operation_count']} ops: {k['ir']}" for k in log.entries}


def _new_kernels(sampler: str, method: str, **options) -> tuple[set, dict]:
    scene, observers = _scene("cornell-glossy"), list(_rig("cornell-glossy", "stereo:0.065"))
    settings = RenderSettings(
        method=method, time=1.5, seed=2, sampler=sampler, quiet=True, **options
    )
    settings = settings.validate()
    with kernel_log(keep_ir=True) as log:
        warm_up(scene, observers, [settings])
    warm = _kernel_hashes(log)
    with kernel_log(keep_ir=True) as log:
        (run,) = in_turn(scene, observers, [settings])
    timed = _kernel_hashes(log)
    return {h: timed[h] for h in timed.keys() - warm.keys()}, run.stats


@pytest.mark.parametrize("method", ["multiview", "independent"])
def test_time_budget_meets_no_new_kernel(method):
    new, stats = _new_kernels("independent", method)
    sizes = stats["pass_spp"]
    assert len(set(sizes)) >= 2, sizes  # the passes did change size
    assert not new, f"{len(new)} kernels compiled inside the budget (pass spp {sizes}): {new}"


def test_measured_share_choice_meets_no_new_kernel(monkeypatch):
    """Both pilots rendered (no cap): their half-size films are kernels of
    their own, which the warm-up compiles (mvpt.integrators.choice.warm_up_jobs)."""
    from mvpt.integrators import choice

    monkeypatch.setattr(choice, "PILOT_CAP", float("inf"))
    new, stats = _new_kernels("independent", "multiview", share_choice="measured")
    assert set(stats["share_choice"]["candidates"]) == set(choice.CANDIDATES)
    assert not new, f"{len(new)} kernels compiled inside the budget: {list(new)}"


def test_stratified_sampler_compiles_per_pass_size():
    """The twin: multijitter bakes each pass's spp into its kernels."""
    new, stats = _new_kernels("multijitter", "multiview")
    assert len(set(stats["pass_spp"])) >= 2
    assert new


def test_stats_tell_compile_from_render_time(tmp_path):
    """stats.json has compile_seconds (kernel compile time, mvpt.kernels) apart
    from render_seconds; a second identical render finds its kernels in memory."""
    import drjit as dr

    from mvpt.api import render
    from mvpt.io import read_stats
    from mvpt.job import Job

    job = Job(scene="cornell-box", rig="stereo:0.065", resolution=(16, 12))
    job.settings.spp, job.settings.quiet = 2, True
    dr.flush_kernel_cache()  # the first render compiles, or reads the disk cache
    first = render(job)
    second = render(job)
    first.save(tmp_path)
    stats = read_stats(tmp_path / "stats.json")
    assert stats["compile_seconds"] >= 0 and stats["render_seconds"] >= 0
    assert stats["compile_seconds"] + stats["render_seconds"] == pytest.approx(stats["seconds"])
    assert second.stats["compile_seconds"] < first.stats["compile_seconds"]
