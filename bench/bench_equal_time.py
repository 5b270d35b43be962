"""Equal time: the independent method against the multi-view method.

For each config (scene x rig) both methods render the same observers for the
same wall-clock budget (``RenderSettings(time=SECONDS)``), both with the
``multijitter`` sampler (the independent method's best sampler; the
multi-view method's prefixes are stratified the same way), through the
equal-time driver :mod:`mvpt.compare.equal_time`: one untimed warm-up pass
each (it includes JIT compilation) and one untimed render of a whole
wavefront (``warmup_fill_spp``: the working set allocated and touched once, as
in every later pass); then the two timed renders of a repetition run in turn,
one pass of each at a time, each counting only its own time against its
budget, so that both see the same machine load.  The method that starts flips
per config and per repetition.  Both methods use the same seeds (repetition
``r`` has seed ``r``) and the defaults for a static scene (film points on one
Sobol sequence over the whole render, one pattern per view, no weight-sum
control variate).

Reference: a long independent render (multijitter) in TWO halves with
different seeds, cached in ``bench/cache/`` as ``.npz`` keyed by a hash of
(scene, rig, resolution, spp, max depth, sampler, seeds, mvpt version).  Its
spp is at least ``--reference-factor`` (4) times the spp the independent
method reached in the timed render, rounded up to the next value
``2 x (4m)^2`` (so that caches are reused), unless ``--reference-spp`` sets
it.  Metrics (``common.view_metrics``) per view, then averaged over views,
each corrected by the reference's own variance: linear MSE, relative MSE,
tone-mapped MSE (approximate), the MSE of 8x8 block means (the error above the
scale of a pixel, where errors correlated between pixels do not average out)
and fireflies.

Per config: the ratios independent / multi-view of each metric (the
time-to-equal-quality speed-up when MSE ~ 1 / time), the spp each method
reached and the multi-view statistics (contributions per path, the selection
funnel, the seconds per stage), against the targets in ``TARGETS``.

Two further series (``--parts``):

* ``contributions``: contributions per path and the sharing overhead per path
  against the number of observers (cornell-box, grid:NxN:0.05, N = 1..5, 64x64,
  4 spp, not timed against anything), plotted to
  ``bench/results/multiview-contributions.png``;
* ``bias``: cornell-box grid:3x3:0.05 at 64x64, multi-view with weights
  ``paper``, ``selected`` and the default (``unbiased``), 256 spp each, against
  a high-spp independent reference: the mean relative difference of each
  view's mean and the mean over 8x8 blocks of |diff| / ref (a figure, not a
  pass/fail; an independent render with the same spp gives the noise floor).

Results: ``bench/results/equal-time-<backend>.json``, ``.md`` and ``.png``
(a bar plot of the ratios; ``equal_time_report.py``).  The single renders, the
references and the two series are in ``equal_time_series.py``.  The full run is
``--resolution 256 --seconds 60``.

    .venv/bin/python bench/bench_equal_time.py                          # full run
    .venv/bin/python bench/bench_equal_time.py --resolution 128 --seconds 20
    .venv/bin/python bench/bench_equal_time.py --configs cornell-box:stereo:0.065 --parts equal-time

Notes.  The time budget is checked between passes and kernel launches are
asynchronous on the LLVM backend, so every pass ends with
``dr.sync_thread()`` (``--no-pass-sync`` turns it off).  Reference halves use
``(4m)^2`` spp: multijitter stratifies that exactly, and it keeps every
wavefront chunk a multiple of 16 lanes (on the LLVM backend a wavefront of
another size can crash with SIGFPE in ``CameraArray.pixel_of``).
"""

from __future__ import annotations

import argparse
import faulthandler
import math
import time
from pathlib import Path

import numpy as np
from common import (
    METRICS,
    RESULTS_DIR,
    fmt,
    image_metrics,
    machine_info,
    peak_rss_mib,
    ratio,
    read_json,
    run_entry,
    select_backend,
    write_json,
    write_text,
)
from equal_time_report import (
    FULL_RESOLUTION,
    FULL_SECONDS,
    METHODS,
    SAMPLER,
    SPLIT_KEYS,
    plot_contributions,
    plot_ratios,
    render_markdown,
)
from equal_time_series import (
    FUNNEL,
    WARMUP_SEED,
    bench_settings,
    get_reference,
    load_config,
    run_bias,
    run_contributions,
    spp_ladder,
)

from mvpt.compare import equal_time

DEFAULT_CONFIGS = (
    "cornell-box:stereo:0.065",
    "cornell-box:grid:3x3:0.05",
    "cornell-box:grid:5x5:0.05",
    "cornell-box:orbit:9:20",
    "cornell-glossy:grid:3x3:0.05",
)
#: Targets on the corrected linear MSE ratio independent / multi-view.
TARGETS = {
    "cornell-box:stereo:0.065": 1.5,
    "cornell-box:grid:3x3:0.05": 3.0,
    "cornell-box:grid:5x5:0.05": 5.0,
    "cornell-glossy:grid:3x3:0.05": 2.0,
}
PARTS = ("equal-time", "contributions", "bias")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description="Equal-time comparison of the independent and the multi-view method.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--backend", default="llvm", choices=("llvm", "cuda"))
    p.add_argument(
        "--configs",
        nargs="+",
        default=list(DEFAULT_CONFIGS),
        metavar="SCENE:RIG",
        help="configs to run, e.g. cornell-box:stereo:0.065",
    )
    p.add_argument(
        "--resolution",
        type=int,
        default=FULL_RESOLUTION,
        help="width = height of each view (below 256 is a reduced run)",
    )
    p.add_argument(
        "--seconds",
        type=float,
        default=FULL_SECONDS,
        help="time budget per method and config (below 60 is a reduced run)",
    )
    p.add_argument("--repeats", type=int, default=1, help="timed renders per method and config")
    p.add_argument("--max-depth", type=int, default=8)
    p.add_argument(
        "--view-patterns",
        action="store_true",
        help="multi-view renders with view_patterns on (mvpt.integrators.view_patterns)",
    )
    p.add_argument(
        "--reference-spp",
        type=int,
        default=None,
        help="total spp of each reference (both halves; rounded up to 2 x (4m)^2); default: "
        "the smallest such value >= --reference-factor x the independent method's spp",
    )
    p.add_argument("--reference-factor", type=float, default=4.0)
    p.add_argument("--no-cache", action="store_true", help="re-render references, ignore cache")
    p.add_argument(
        "--parts",
        nargs="+",
        default=list(PARTS),
        choices=PARTS,
        help="which parts to run (the others are kept from an earlier results file)",
    )
    p.add_argument("--contrib-resolution", type=int, default=64)
    p.add_argument("--contrib-spp", type=int, default=4)
    p.add_argument("--bias-resolution", type=int, default=64)
    p.add_argument("--bias-spp", type=int, default=256)
    p.add_argument(
        "--bias-reference-spp",
        type=int,
        default=4096,
        help="both halves together, rounded up to 2 x (4m)^2",
    )
    p.add_argument(
        "--no-pass-sync",
        action="store_true",
        help="do not make each render pass wait for its kernels (see the module docstring)",
    )
    p.add_argument("--out-dir", type=Path, default=RESULTS_DIR, help="where results go")
    p.add_argument("--no-write", action="store_true", help="print only, write no files")
    args = p.parse_args(argv)
    if args.repeats < 1:
        p.error("--repeats must be >= 1")
    if args.seconds <= 0:
        p.error("--seconds must be > 0")
    if args.reference_spp is not None and args.reference_spp < 2:
        p.error("--reference-spp must be >= 2 (two halves)")
    for c in args.configs:
        scene, _, rig = c.partition(":")
        if not scene or not rig:
            p.error(f"config {c!r} is not SCENE:RIG (e.g. cornell-box:stereo:0.065)")
    return args


# --------------------------------------------------------------------------- setup


def install_pass_sync() -> None:
    """Make every render pass wait for its kernels, so the time budget sees real time.

    ``render_job`` calls ``Film.add_samples`` once per pass; waiting there makes the
    elapsed time it checks include the pass's (asynchronously launched) work.
    """
    import drjit as dr

    from mvpt.film import Film

    if getattr(Film.add_samples, "_bench_synced", False):
        return
    original = Film.add_samples

    def add_samples(self, spp: float) -> None:
        dr.eval(self.data, self.weight_sum, self.nonfinite)
        dr.sync_thread()
        original(self, spp)

    add_samples._bench_synced = True
    Film.add_samples = add_samples


# ---------------------------------------------------------------------- equal time


def summarize_multiview(stats_list: list[dict], seconds: float) -> dict:
    """The multi-view statistics of the timed renders, summed over repetitions."""
    total: dict = {}
    split = dict.fromkeys(SPLIT_KEYS, 0.0)
    for st in stats_list:
        for k in ("paths", "shareable_paths", "contributions", "visibility_rays", *FUNNEL):
            total[k] = total.get(k, 0) + int(st.get(k, 0))
        for k in SPLIT_KEYS:
            split[k] += float(st.get("seconds_split", {}).get(k, 0.0))
    paths = max(total.get("paths", 0), 1)
    cand = max(total.get("candidate_shifts", 0), 1)
    split_sum = sum(split.values()) or 1.0
    return {
        "contributions_per_path": total.get("contributions", 0) / paths,
        "shareable_fraction": total.get("shareable_paths", 0) / paths,
        "funnel": {k: total.get(k, 0) for k in FUNNEL},
        "funnel_fraction_of_candidates": {k: total.get(k, 0) / cand for k in FUNNEL},
        "counts": total,
        "seconds_split": split,
        "seconds_split_fraction": {k: v / split_sum for k, v in split.items()},
        "seconds_split_total": sum(split.values()),
        "render_seconds": seconds,
    }


def warmup_fill_spp(observers) -> int:
    """The spp of a render whose one pass fills a whole wavefront (>= 4): a process's
    first render at full wavefront size is slower (its arrays are new memory), and
    the timed renders reach that size in their third pass, so the warm-up goes
    there first, for both methods alike."""
    from mvpt.job import RenderSettings

    pixels = sum(o.width * o.height for o in observers)
    return max(4, -(-RenderSettings().wavefront_size // pixels))


def timed_runs(index: int, scene, observers, args, common: dict, log) -> tuple[dict, dict]:
    """(warm-up seconds, timed runs) per method: the warm-up, then the repetitions,
    each the two methods in turn (the one that starts flips)."""
    fill = warmup_fill_spp(observers)
    jobs = [bench_settings(method=m, seed=WARMUP_SEED, **common) for m in METHODS]
    warmup = equal_time.warm_up(scene, observers, jobs, fill_spp=fill)
    warmup = dict(zip(METHODS, warmup, strict=True))
    log("  warm-up " + ", ".join(f"{m} {s:.2f} s" for m, s in warmup.items()) + f" ({fill} spp)")
    runs: dict[str, list[dict]] = {m: [] for m in METHODS}
    for rep in range(args.repeats):
        order = METHODS if (index + rep) % 2 == 0 else METHODS[::-1]
        jobs = [bench_settings(method=m, time=args.seconds, seed=rep, **common) for m in order]
        for method, run in zip(order, equal_time.in_turn(scene, observers, jobs), strict=True):
            r = run_entry(run, observers)
            runs[method].append(r)
            log(f"  rep {rep} {method:11s} {r['seconds']:6.2f} s, {r['spp']:.0f} spp")
            if r["seconds"] > 1.25 * args.seconds + 5:
                log(f"  WARNING: {method} took {r['seconds']:.1f} s for {args.seconds:g} s")
    return warmup, runs


def config_reference(scene, observers, scene_name, rig, runs, args, log) -> dict:
    """The reference of a config: ``--reference-factor`` x the independent spp (on the
    ladder), or ``--reference-spp``."""
    spp_ind = max(r["spp"] for r in runs["independent"])
    s_ind = float(np.mean([r["seconds"] for r in runs["independent"]]))
    if args.reference_spp:
        ref_spp = spp_ladder(args.reference_spp)
        reuse = ref_spp
    else:
        ref_spp = spp_ladder(args.reference_factor * spp_ind)
        reuse = 64 * ref_spp  # any cached reference with more spp will do
    factor = ref_spp / spp_ind if spp_ind else math.inf
    if factor < args.reference_factor:
        log(f"  note: reference has only {factor:.1f}x the independent spp (the correction helps)")
    return get_reference(
        scene, observers, scene_name, rig, args.resolution, ref_spp, args.max_depth, log,
        reuse_up_to=reuse, no_cache=args.no_cache,
        estimate_s=s_ind * ref_spp / spp_ind if spp_ind else None,
    )  # fmt: skip


def method_figures(runs: dict, warmup: dict, ref: dict) -> tuple[dict, dict]:
    """(metrics per method, averaged over repetitions; ratios independent / multi-view)."""
    methods = {}
    for method in METHODS:
        reps = [image_metrics(r["images"], ref) for r in runs[method]]
        keys = [k for k in reps[0] if k != "per_view"]
        mean = {k: float(np.mean([m[k] for m in reps])) for k in keys}
        methods[method] = {
            **mean,
            "spp": [r["spp"] for r in runs[method]],
            "seconds": [r["seconds"] for r in runs[method]],
            "warmup_s": warmup[method],
            "per_view_rep0": reps[0]["per_view"],
        }
    ind, mv = methods["independent"], methods["multiview"]
    ratios = {m: ratio(ind[m], mv[m]) for m in METRICS}
    ratios.update({f"{m}_raw": ratio(ind[f"{m}_raw"], mv[f"{m}_raw"]) for m in METRICS})
    ratios["fireflies"] = ratio(ind["fireflies"], mv["fireflies"])
    # MSE ~ 1 / time: the speed-up with the small differences in render time removed.
    t_ind, t_mv = np.mean(ind["seconds"]), np.mean(mv["seconds"])
    ratios["mse_time_normalized"] = (
        ratios["mse"] * t_ind / t_mv if ratios["mse"] not in (None, math.inf) else ratios["mse"]
    )
    return methods, ratios


def run_config(index: int, config: str, args: argparse.Namespace, log) -> dict:
    """One config's entry of the results file."""
    scene_name, _, rig = config.partition(":")
    scene, observers = load_config(scene_name, rig, args.resolution)
    log(f"equal time: {config}, {len(observers)} views at {args.resolution}^2, "
        f"{args.seconds:g} s per method")  # fmt: skip
    common = {"max_depth": args.max_depth}
    if args.view_patterns:
        common["multiview"] = {"view_patterns": True}
    warmup, runs = timed_runs(index, scene, observers, args, common, log)
    ref = config_reference(scene, observers, scene_name, rig, runs, args, log)
    methods, ratios = method_figures(runs, warmup, ref)
    ind, mv = methods["independent"], methods["multiview"]
    spp_ind = max(ind["spp"])
    target = TARGETS.get(config)
    seconds_mv = float(np.mean(mv["seconds"]))
    mv_stats = summarize_multiview([r["stats"] for r in runs["multiview"]], seconds_mv)
    log(
        f"  MSE ind {ind['mse']:.3e} mv {mv['mse']:.3e} ratio {fmt(ratios['mse'])}; "
        f"relMSE {fmt(ratios['relmse'])}; tonemap {fmt(ratios['tonemap_mse'])}; "
        f"contributions/path {mv_stats['contributions_per_path']:.2f}"
    )
    return {
        "config": config,
        "scene": scene_name,
        "rig": rig,
        "observers": len(observers),
        "repeats": args.repeats,
        "independent": ind,
        "multiview": mv,
        "ratios": ratios,
        "target": target,
        "target_met": None if target is None or ratios["mse"] is None else ratios["mse"] >= target,
        "multiview_stats": mv_stats,
        "reference": {
            "spp": ref["spp_actual"],
            "spp_over_independent": ref["spp_actual"] / spp_ind if spp_ind else None,
            "seconds": ref["seconds"],
            "cached": ref["cached"],
            "path": ref.get("path"),
            "ref_var_over_multiview_mse_raw": mv["mse_ref_var"] / mv["mse_raw"]
            if mv["mse_raw"]
            else None,
        },
        "peak_rss_mib": peak_rss_mib(),
        "timestamp": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


#: Settings that must match for equal-time entries of one results file to be merged.
EQUAL_TIME_KEYS = (
    "resolution",
    "seconds",
    "repeats",
    "max_depth",
    "reference_factor",
    "view_patterns",
)


def write_all(data: dict, args: argparse.Namespace, log) -> str:
    """Write the JSON, Markdown and plots (all of ``data`` so far); returns the Markdown."""
    md = render_markdown(data)
    if not args.no_write:
        stem = f"equal-time-{args.backend}"
        write_json(args.out_dir / f"{stem}.json", data)
        write_text(args.out_dir / f"{stem}.md", md)
        plot_ratios(data, args.out_dir / f"{stem}.png")
        plot_contributions(data, args.out_dir / "multiview-contributions.png")
        log(f"  wrote {args.out_dir}/{stem}.json, .md, .png, multiview-contributions.png")
    return md


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv)
    # A crash in a kernel (SIGFPE, SIGSEGV) should at least say where it happened.
    faulthandler.enable()
    variant = select_backend(args.backend)
    if not args.no_pass_sync:
        install_pass_sync()

    def log(msg: str) -> None:
        print(msg, flush=True)

    t_start = time.perf_counter()
    json_path = args.out_dir / f"equal-time-{args.backend}.json"
    old = read_json(json_path) or {}
    data = {
        "benchmark": "equal-time",
        "backend": args.backend,
        "variant": variant,
        "sampler": SAMPLER,
        "pass_sync": not args.no_pass_sync,
        "machine": machine_info(variant),
    }
    for part in ("equal_time", "contributions", "bias"):
        if part in old and old.get("backend") == args.backend:
            data[part] = old[part]

    if "equal-time" in args.parts:
        settings = {
            "resolution": args.resolution,
            "seconds": args.seconds,
            "repeats": args.repeats,
            "max_depth": args.max_depth,
            "reference_factor": args.reference_factor,
            "reference_spp_option": args.reference_spp,
            "reduced": args.resolution < FULL_RESOLUTION or args.seconds < FULL_SECONDS,
            "view_patterns": args.view_patterns,
        }
        # Configs of an earlier run with the same settings are kept (a subset can be rerun).
        prev = data.get("equal_time") or {}
        same = all(prev.get(k) == settings[k] for k in EQUAL_TIME_KEYS)
        by_config = {e["config"]: e for e in prev.get("configs", [])} if same else {}
        data["equal_time"] = {**settings, "configs": list(by_config.values())}
        for i, config in enumerate(args.configs):
            by_config[config] = run_config(i, config, args, log)
            order = [c for c in DEFAULT_CONFIGS if c in by_config]
            order += [c for c in by_config if c not in order]
            data["equal_time"]["configs"] = [by_config[c] for c in order]
            write_all(data, args, log)
    if "contributions" in args.parts:
        data["contributions"] = run_contributions(args, log)
        write_all(data, args, log)
    if "bias" in args.parts:
        data["bias"] = run_bias(args, log)
    data["wall_seconds_last_run"] = time.perf_counter() - t_start
    data["timestamp"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    md = write_all(data, args, log)
    print("\n" + md, flush=True)
    log(f"total {time.perf_counter() - t_start:.0f} s")
    return data


if __name__ == "__main__":
    main()
