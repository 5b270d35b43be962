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

import drjit as dr
import pytest
from test_multiview import _rig, _scene

from mvpt.compare.equal_time import in_turn, warm_up
from mvpt.job import RenderSettings


def _kernel_hashes() -> dict[str, str]:
    """The JIT kernels launched since the last call: hash -> the start of its IR."""
    history = dr.kernel_history()
    return {
        k["hash"]: f"{k['operation_count']} ops: {k['ir'].getvalue()}"
        for k in history
        if k.get("type") == dr.KernelType.JIT
    }


def _new_kernels(sampler: str, method: str) -> tuple[set, dict]:
    scene, observers = _scene("cornell-glossy"), list(_rig("cornell-glossy", "stereo:0.065"))
    settings = RenderSettings(method=method, time=1.5, seed=2, sampler=sampler, quiet=True)
    settings = settings.validate()
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()
        warm_up(scene, observers, [settings])
        warm = _kernel_hashes()
        (run,) = in_turn(scene, observers, [settings])
        timed = _kernel_hashes()
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    return {h: timed[h] for h in timed.keys() - warm.keys()}, run.stats


@pytest.mark.parametrize("method", ["multiview", "independent"])
def test_time_budget_meets_no_new_kernel(method):
    new, stats = _new_kernels("independent", method)
    sizes = stats["pass_spp"]
    assert len(set(sizes)) >= 2, sizes  # the passes did change size
    assert not new, f"{len(new)} kernels compiled inside the budget (pass spp {sizes}): {new}"


def test_stratified_sampler_compiles_per_pass_size():
    """The twin: multijitter bakes each pass's spp into its kernels."""
    new, stats = _new_kernels("multijitter", "multiview")
    assert len(set(stats["pass_spp"])) >= 2
    assert new
