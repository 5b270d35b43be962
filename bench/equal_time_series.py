"""The renders of ``bench_equal_time.py`` besides the timed ones: one render on its
own, the two-half references on a ladder of spp (cached), and the two series
``contributions`` (contributions and sharing overhead per path against the number
of observers) and ``bias`` (the approximate weights against a reference).
"""

from __future__ import annotations

import math

import numpy as np
from common import (
    LUMA,
    block_means,
    load_builtin,
    load_reference,
    render_reference,
    run_entry,
)
from equal_time_report import METHODS, SAMPLER, STAGES

from mvpt.compare import equal_time

WARMUP_SEED = 10_000
REFERENCE_SEEDS = (1_000_001, 1_000_002)
FUNNEL = ("candidate_shifts", "passed_cheap_tests", "visible", "kept_by_roulette")
#: The multi-view method with every chunk in stages, for the split per stage.
STAGED = {"fused_max_members": 0}
#: The stages the independent method has no counterpart of.
OVERHEAD_STAGES = ("visibility", "selection", "splat")
CONTRIB_GRIDS = (1, 2, 3, 4, 5)
BIAS_RIG = "grid:3x3:0.05"
BIAS_WEIGHTS = ("paper", "selected", "unbiased")
BIAS_BLOCK = 8


def load_config(scene_name: str, rig: str, resolution: int):
    """(Mitsuba scene, observers at resolution x resolution) of a built-in scene and rig."""
    _, scene, observers = load_builtin(scene_name, rig, resolution)
    return scene, observers


def bench_settings(**settings):
    from mvpt.job import RenderSettings

    settings = {"method": "independent", "sampler": SAMPLER, "quiet": True, **settings}
    return RenderSettings(**settings).validate()


def render(scene, observers, **settings) -> dict:
    """One render on its own (references, fixed-spp series), as ``common.run_entry`` keeps it."""
    return run_entry(equal_time.render_one(scene, observers, bench_settings(**settings)), observers)


# ----------------------------------------------------------------------- reference


def spp_ladder(n: float) -> int:
    """The smallest total reference spp >= n of the form 2 * (4m)^2 (two halves).

    Each half's spp is a square of a multiple of 4: multijitter stratifies it
    exactly (no rounding), and it is a multiple of 16, which keeps every
    wavefront chunk a multiple of 16 lanes (see the note in the module docstring).
    """
    m = max(1, math.ceil(math.sqrt(max(n, 2) / 2) / 4))
    return 2 * (4 * m) ** 2


def ladder_values(lo: float, hi: float) -> list[int]:
    out, v = [], spp_ladder(lo)
    while v <= hi:
        out.append(v)
        v = spp_ladder(v + 1)
    return out


def reference_key(scene: str, rig: str, resolution: int, spp: int, max_depth: int) -> dict:
    import mvpt

    return {
        "scene": scene,
        "rig": rig,
        "resolution": resolution,
        "spp": spp,
        "max_depth": max_depth,
        "sampler": SAMPLER,
        "seeds": list(REFERENCE_SEEDS),
        "mvpt": mvpt.__version__,
    }


def get_reference(
    scene,
    observers,
    scene_name: str,
    rig: str,
    resolution: int,
    spp: int,
    max_depth: int,
    log,
    *,
    reuse_up_to: int | None = None,
    no_cache: bool = False,
    estimate_s: float | None = None,
) -> dict:
    """A two-half independent reference of ``spp`` total (cached); reuses a cached one
    with more spp, up to ``reuse_up_to``."""
    if not no_cache:
        candidates = [spp] + [v for v in ladder_values(spp, reuse_up_to or spp) if v != spp]
        for s in candidates:
            key = reference_key(scene_name, rig, resolution, s, max_depth)
            ref = load_reference(key, scene_name)
            if ref is not None:
                log(f"  reference: cached, {ref['spp_actual']:.0f} spp ({ref['path']})")
                return ref
    key = reference_key(scene_name, rig, resolution, spp, max_depth)
    eta = f", estimated {estimate_s:.0f} s" if estimate_s else ""

    def render_half(seed):
        return render(
            scene, observers, method="independent", spp=spp // 2, max_depth=max_depth, seed=seed
        )

    return render_reference(key, scene_name, render_half, REFERENCE_SEEDS, log, no_cache, eta)


# ------------------------------------------------------------------ contributions


def run_contributions(args, log) -> dict:
    """Contributions per path and sharing overhead per path vs the number of observers."""
    res, spp = args.contrib_resolution, args.contrib_spp
    log(f"contributions: cornell-box grid:NxN:0.05, N = 1..5, {res}^2, {spp} spp")
    rows = []
    for n in CONTRIB_GRIDS:
        rig = f"grid:{n}x{n}:0.05"
        scene, observers = load_config("cornell-box", rig, res)
        common = {"spp": spp, "max_depth": args.max_depth}
        row = {"rig": rig, "observers": len(observers)}
        # The multi-view method as it renders (fused where the rig fits), and
        # in stages for the seconds per stage.
        variants = {m: (m, {}) for m in METHODS} | {"staged": ("multiview", STAGED)}
        for name, (method, options) in variants.items():
            kw = {"method": method, "multiview": options, **common}
            render(scene, observers, seed=WARMUP_SEED, **kw)  # warm-up
            r = render(scene, observers, seed=0, **kw)
            st = r["stats"]
            paths = max(int(st.get("paths", 0)), 1)
            row[f"{name}_seconds"] = r["seconds"]
            row[f"{name}_us_per_path"] = 1e6 * r["seconds"] / paths
            if name == "multiview":
                row["paths"] = paths
                row["contributions_per_path"] = float(st.get("contributions_per_path", 0.0))
                row["funnel"] = {k: int(st.get(k, 0)) for k in FUNNEL}
                row["fused"] = st.get("seconds_split", {}).get("fused", 0.0) > 0
            if name == "staged":
                split = st.get("seconds_split", {})
                row["us_per_path_by_stage"] = {k: 1e6 * split.get(k, 0.0) / paths for k in STAGES}
                row["overhead_us_per_path"] = sum(
                    row["us_per_path_by_stage"][k] for k in OVERHEAD_STAGES
                )
        row["us_per_contribution"] = row["multiview_us_per_path"] / max(
            row["contributions_per_path"], 1e-9
        )
        log(
            f"  {rig:14s} K={row['observers']:2d}  contributions/path "
            f"{row['contributions_per_path']:5.2f}  overhead {row['overhead_us_per_path']:6.2f} "
            f"us/path (staged)  mv {row['multiview_us_per_path']:6.2f} us/path "
            f"(staged {row['staged_us_per_path']:6.2f})  "
            f"ind {row['independent_us_per_path']:6.2f} us/path"
        )
        rows.append(row)
    return {
        "scene": "cornell-box",
        "resolution": res,
        "spp": spp,
        "max_depth": args.max_depth,
        "overhead_stages": list(OVERHEAD_STAGES),
        "rows": rows,
    }


# --------------------------------------------------------------------------- bias


def bias_figures(images: np.ndarray, ref: np.ndarray) -> dict:
    """Mean relative difference of the views' means; mean over 8x8 blocks of |diff| / ref."""
    view_rel, block_rel = [], []
    for x, r in zip(images.astype(np.float64), ref, strict=True):
        view_rel.append(x.mean() / r.mean() - 1.0)
        luma = np.array(LUMA)
        bx, br = block_means(x @ luma, BIAS_BLOCK), block_means(r @ luma, BIAS_BLOCK)
        ok = br > 1e-6
        block_rel.append(float(np.mean(np.abs(bx[ok] - br[ok]) / br[ok])))
    return {
        "view_mean_rel_diff": float(np.mean(view_rel)),
        "view_mean_rel_diff_max_abs": float(np.max(np.abs(view_rel))),
        "view_mean_rel_diff_per_view": [float(v) for v in view_rel],
        "block_abs_rel_diff": float(np.mean(block_rel)),
    }


def run_bias(args, log) -> dict:
    res, spp = args.bias_resolution, args.bias_spp
    log(f"bias: cornell-box {BIAS_RIG} at {res}^2, {spp} spp per render")
    scene, observers = load_config("cornell-box", BIAS_RIG, res)
    ref = get_reference(
        scene,
        observers,
        "cornell-box",
        BIAS_RIG,
        res,
        spp_ladder(args.bias_reference_spp),
        args.max_depth,
        log,
        no_cache=args.no_cache,
    )
    ref_img = 0.5 * (ref["h1"].astype(np.float64) + ref["h2"].astype(np.float64))
    # The reference's own noise in the same figures (half against half).
    ref_noise = bias_figures(ref["h1"], ref["h2"].astype(np.float64))
    rows = []

    # The approximate weights with the paper's roulette (without one, "selected" is
    # unbiased), with neither control variate (the weights' own bias), then with the
    # halves' one.  A case's control variate: "none", "halves" or "default".
    def approximate(cv: str) -> list[tuple]:
        tag = ", control variate" if cv == "halves" else ""
        return [
            ("multiview", {"weights": w, "jacobian_selection": True}, cv,
             f"multiview weights={w}, p_jac on{tag}")
            for w in BIAS_WEIGHTS[:2]
        ]  # fmt: skip

    cases = [("independent", {}, "default", "independent (noise floor)"), *approximate("none")]
    cases += [("multiview", {"jacobian_selection": True}, "none", "multiview unbiased, p_jac on")]
    cases += [("multiview", {}, "none", "multiview unbiased, no control variate")]
    cases += [("multiview", {}, "default", "multiview default (unbiased)")]
    cases += [("multiview", {}, "halves", "multiview unbiased, control variate")]
    cases += approximate("halves")
    for method, options, control_variate, label in cases:
        common = {
            "spp": spp,
            "max_depth": args.max_depth,
            "multiview": options,
            "control_variate": control_variate == "halves",
            "emitter_control_variate": control_variate == "default",
        }
        render(scene, observers, method=method, seed=WARMUP_SEED, **{**common, "spp": 4})
        r = render(scene, observers, method=method, seed=1, **common)
        fig = bias_figures(r["images"], ref_img)
        rows.append(
            {
                "case": label,
                "method": method,
                "options": options,
                "control_variate": control_variate,
                "spp": r["spp"],
                "seconds": r["seconds"],
                **fig,
            }
        )
        log(
            f"  {label:48s} view-mean diff {100 * fig['view_mean_rel_diff']:+.2f} % "
            f"(max |.| {100 * fig['view_mean_rel_diff_max_abs']:.2f} %), "
            f"8x8 blocks |diff|/ref {100 * fig['block_abs_rel_diff']:.2f} %  ({r['seconds']:.1f} s)"
        )
    return {
        "scene": "cornell-box",
        "rig": BIAS_RIG,
        "resolution": res,
        "spp": spp,
        "max_depth": args.max_depth,
        "block": BIAS_BLOCK,
        "reference": {
            "spp": ref["spp_actual"],
            "seconds": ref["seconds"],
            "cached": ref["cached"],
            "half_vs_half": ref_noise,
        },
        "rows": rows,
    }
