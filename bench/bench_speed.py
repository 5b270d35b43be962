"""Speed: our independent path tracer against Mitsuba's own ``path`` integrator.

Both render the same observers (default: the ``grid:3x3:0.05`` rig, 9 views at
256x256) of a built-in scene with the same sampler, 64 spp and max depth 8, in
the same process.  After one untimed warm-up each (it includes JIT
compilation), the two methods are timed alternately, ``--repeats`` times each;
the order flips every repetition so that neither always runs on a warm cache.

* Mitsuba: one ``mi.render`` per observer; ``np.array(img)`` inside the timed
  region forces Dr.Jit's asynchronous kernels to finish.
* ours: one ``mvpt.integrators.render_job`` call for all observers (it returns
  NumPy images, so it has finished when it returns).

Reported per sampler: median seconds and Msamples/s of each method, the ratio
ours / Mitsuba (median of the per-repetition ratios, which is robust on a noisy
machine) against the target ``ratio <= 1.25``, and as a sanity check the mean
of all pixels of both methods (they estimate the same integral and should
agree to about 1 %).  Results are merged into
``bench/results/speed-<scene>-<backend>.json`` (one entry per sampler) and
``bench/results/speed-<scene>-<backend>.md``.

    .venv/bin/python bench/bench_speed.py                      # cornell-box, independent
    .venv/bin/python bench/bench_speed.py --sampler multijitter --repeats 2
    .venv/bin/python bench/bench_speed.py --all                # both scenes, both samplers
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from common import (
    RESULTS_DIR,
    load_builtin,
    machine_info,
    machine_line,
    markdown_table,
    median,
    peak_rss_mib,
    read_json,
    select_backend,
    timed,
    write_json,
    write_text,
)

TARGET_RATIO = 1.25
ALL_SCENES = ("cornell-box", "cornell-glossy")
ALL_SAMPLERS = ("independent", "multijitter")
SAMPLER_CHOICES = ("independent", "stratified", "multijitter", "orthogonal", "ldsampler")
WARMUP_SEED = 10_000
#: Settings that must match for entries of one results file to be comparable.
CONFIG_KEYS = ("rig", "resolution", "spp", "max_depth")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description="Time our independent path tracer against Mitsuba's 'path' integrator.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--scene", default="cornell-box", help="built-in scene name")
    p.add_argument(
        "--all",
        action="store_true",
        help=f"run scenes {', '.join(ALL_SCENES)} with samplers {', '.join(ALL_SAMPLERS)}",
    )
    p.add_argument("--sampler", default="independent", choices=SAMPLER_CHOICES)
    p.add_argument("--backend", default="llvm", choices=("llvm", "cuda"))
    p.add_argument("--repeats", type=int, default=3, help="timed repetitions per method")
    p.add_argument("--rig", default="grid:3x3:0.05", help="rig around the scene camera")
    p.add_argument("--resolution", type=int, default=256, help="width = height of each view")
    p.add_argument("--spp", type=int, default=64)
    p.add_argument("--max-depth", type=int, default=8)
    p.add_argument("--out-dir", type=Path, default=RESULTS_DIR, help="where results go")
    p.add_argument("--no-write", action="store_true", help="print only, write no files")
    args = p.parse_args(argv)
    if args.repeats < 1:
        p.error("--repeats must be >= 1")
    return args


def run_case(scene_name: str, sampler: str, args: argparse.Namespace, log) -> dict:
    """Warm up and time both methods for one scene and sampler; returns the result entry."""
    import mitsuba as mi

    from mvpt.camera import sensor_dict
    from mvpt.integrators import render_job
    from mvpt.job import RenderSettings

    _, scene, observers = load_builtin(scene_name, args.rig, args.resolution)
    sensors = [mi.load_dict(sensor_dict(o, args.spp, sampler)) for o in observers]
    integrator = mi.load_dict({"type": "path", "max_depth": args.max_depth})

    def mitsuba(seed: int) -> list[np.ndarray]:
        return [
            np.array(mi.render(scene, sensor=s, integrator=integrator, spp=args.spp, seed=seed))
            for s in sensors
        ]

    spp_used = {}

    def ours(seed: int) -> list[np.ndarray]:
        settings = RenderSettings(
            method="independent",
            spp=args.spp,
            max_depth=args.max_depth,
            sampler=sampler,
            seed=seed,
            quiet=True,
        )
        images, stats = render_job(scene, observers, settings)
        spp_used.update(stats["spp"])
        return [images[o.name] for o in observers]

    methods = {"mitsuba": mitsuba, "ours": ours}
    warmup = {}
    for name, fn in methods.items():
        warmup[name], _ = timed(lambda fn=fn: fn(WARMUP_SEED))
        log(f"  warm-up {name:8s} {warmup[name]:7.2f} s")

    seconds: dict[str, list[float]] = {name: [] for name in methods}
    pixel_sum = dict.fromkeys(methods, 0.0)
    pixel_count = dict.fromkeys(methods, 0)
    for r in range(args.repeats):
        order = ("mitsuba", "ours") if r % 2 == 0 else ("ours", "mitsuba")
        for name in order:
            t, images = timed(lambda name=name, r=r: methods[name](r))
            seconds[name].append(t)
            pixel_sum[name] += float(sum(img.astype(np.float64).sum() for img in images))
            pixel_count[name] += sum(img.size for img in images)
            log(f"  rep {r}    {name:8s} {t:7.2f} s")

    spp = max(spp_used.values()) if spp_used else args.spp
    samples = sum(o.pixel_count for o in observers) * spp
    ratios = [o / m for o, m in zip(seconds["ours"], seconds["mitsuba"], strict=True)]
    ratio = median(ratios)
    means = {name: pixel_sum[name] / pixel_count[name] for name in methods}
    rel_diff = means["ours"] / means["mitsuba"] - 1.0 if means["mitsuba"] else float("nan")

    def summary(name: str) -> dict:
        med = median(seconds[name])
        return {
            "median_s": med,
            "seconds": seconds[name],
            "warmup_s": warmup[name],
            "msamples_per_s": samples / med / 1e6,
        }

    return {
        "scene": scene_name,
        "sampler": sampler,
        "observers": len(observers),
        "samples": samples,
        "spp_actual": spp,
        "repeats": args.repeats,
        "mitsuba": summary("mitsuba"),
        "ours": summary("ours"),
        "ratio_ours_over_mitsuba": ratio,
        "ratios": ratios,
        "target_ratio": TARGET_RATIO,
        "target_met": ratio <= TARGET_RATIO,
        "pixel_mean": {**means, "relative_difference": rel_diff},
        "pixel_means_agree_1pct": abs(rel_diff) <= 0.01,
        "peak_rss_mib": peak_rss_mib(),
        "timestamp": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def render_markdown(data: dict) -> str:
    """The results file as a short Markdown report, one table row per sampler."""
    m = data["machine"]
    head = (
        f"### Speed: {data['scene']}, {data['backend']} ({m['variant']})\n\n"
        f"{data['observers']} observers (`{data['rig']}`) at "
        f"{data['resolution']}x{data['resolution']}, {data['spp']} spp, "
        f"max depth {data['max_depth']}; Mitsuba `path` (one `mi.render` per view) vs "
        f"ours (`render_job`, all views at once). Median over repetitions; ratio = "
        f"median of per-repetition ours/Mitsuba; target ratio <= {TARGET_RATIO}.\n\n"
    )
    headers = [
        "sampler",
        "reps",
        "Mitsuba s",
        "Mitsuba Ms/s",
        "ours s",
        "ours Ms/s",
        "ours/Mitsuba",
        f"<= {TARGET_RATIO}",
        "mean Mitsuba",
        "mean ours",
        "diff",
        "peak RSS MiB",
    ]
    rows = []
    for sampler, e in data["samplers"].items():
        pm = e["pixel_mean"]
        rows.append(
            [
                sampler,
                str(e["repeats"]),
                f"{e['mitsuba']['median_s']:.2f}",
                f"{e['mitsuba']['msamples_per_s']:.2f}",
                f"{e['ours']['median_s']:.2f}",
                f"{e['ours']['msamples_per_s']:.2f}",
                f"{e['ratio_ours_over_mitsuba']:.2f}",
                "met" if e["target_met"] else "NOT met",
                f"{pm['mitsuba']:.5f}",
                f"{pm['ours']:.5f}",
                f"{100 * pm['relative_difference']:+.2f} %",
                f"{e['peak_rss_mib']:.0f}",
            ]
        )
    peak = " Peak RSS is the process's peak so far (it includes earlier cases of the same run)."
    tail = machine_line(m, "." + peak)
    return head + markdown_table(headers, rows) + tail


def merge_results(path: Path, base: dict, entry: dict) -> dict:
    """Add ``entry`` to the results file's samplers, keeping others with the same config."""
    old = read_json(path)
    samplers = {}
    if old and all(old.get(k) == base[k] for k in CONFIG_KEYS):
        samplers = dict(old.get("samplers", {}))
    samplers[entry["sampler"]] = entry
    order = {s: i for i, s in enumerate(SAMPLER_CHOICES)}
    return {**base, "samplers": dict(sorted(samplers.items(), key=lambda kv: order[kv[0]]))}


def main(argv: list[str] | None = None) -> list[dict]:
    args = parse_args(argv)
    variant = select_backend(args.backend)
    scenes = ALL_SCENES if args.all else (args.scene,)
    samplers = ALL_SAMPLERS if args.all else (args.sampler,)

    def log(msg: str) -> None:
        print(msg, flush=True)

    reports = []
    for scene_name in scenes:
        for sampler in samplers:
            log(f"speed: {scene_name}, sampler {sampler}, backend {args.backend}")
            entry = run_case(scene_name, sampler, args, log)
            base = {
                "benchmark": "speed",
                "scene": scene_name,
                "backend": args.backend,
                "variant": variant,
                "rig": args.rig,
                "observers": entry["observers"],
                "resolution": args.resolution,
                "spp": args.spp,
                "max_depth": args.max_depth,
                "target_ratio": TARGET_RATIO,
                "machine": machine_info(variant),
            }
            stem = f"speed-{scene_name}-{args.backend}"
            json_path = args.out_dir / f"{stem}.json"
            data = merge_results(json_path, base, entry)
            md = render_markdown(data)
            if not args.no_write:
                write_json(json_path, data)
                write_text(args.out_dir / f"{stem}.md", md)
                log(f"wrote {json_path} and {stem}.md")
            print("\n" + md, flush=True)
            reports.append(data)
    return reports


if __name__ == "__main__":
    main()
