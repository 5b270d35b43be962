"""Where the error sits after denoising: independent vs multi-view at equal time.

    bench/bench_denoise_errors.py --scene SCENE.xml --rig stereo:0.1857 --seconds 10 --repeats 4

Each repeat renders both methods in turn for SECONDS (64 x 64 per view, box
filter, as bench_suite ran); every render is denoised (Open Image Denoise with
the first-hit features) and its squared error against an independent reference
is split: the share in the worst 1 % of pixels, the MSE without them, and the
shares and MSE ratios of the pixel classes of mvpt.compare.metrics.  Writes
bench/results/denoise-errors-SCENE-RIGKIND-llvm.{json,md}.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
from common import markdown_table, select_backend

RESULTS = Path(__file__).parent / "results"
CACHE = Path(__file__).parent / "cache"
METHODS = ("independent", "multiview")


def errors(images: dict, ref: dict, classes: dict, observers) -> dict:
    """MSE, the worst 1 % of pixels' share of the squared error, the MSE without
    them, and per pixel class its share of the error and its MSE."""
    from mvpt.compare import metrics

    per_pixel = [((images[o.name] - ref[o.name]) ** 2).mean(-1) for o in observers]
    e = np.sort(np.concatenate([p.ravel() for p in per_pixel]))[::-1]
    k = max(1, len(e) // 100)
    sums = [metrics.error_sums(images[o.name], ref[o.name], classes[o.name]) for o in observers]
    class_mse = {}
    for c in metrics.CLASSES:
        n = sum(int(classes[o.name][c].sum()) for o in observers)
        err = sum(
            float(p[classes[o.name][c]].sum()) for p, o in zip(per_pixel, observers, strict=True)
        )
        class_mse[c] = err / n if n else 0.0
    return {
        "mse": float(e.mean()),
        "worst_1pct_share": float(e[:k].sum() / e.sum()),
        "mse_without_worst_1pct": float(e[k:].mean()),
        "class_share": metrics.error_share(sums),
        "class_mse": class_mse,
    }


def summarise(runs: dict, pixel_share: dict) -> dict:
    """Ratios independent / multi-view of the mean errors over the repeats (> 1: mv closer)."""
    from mvpt.compare import metrics

    def mean(n, images, *keys):
        vals = [r[images] for r in runs[n]]
        for k in keys:
            vals = [v[k] for v in vals]
        return float(np.mean(vals))

    out = {"spp": {n: float(np.mean([r["spp"] for r in runs[n]])) for n in METHODS}}
    out["pixel_share"] = pixel_share
    for images in ("noisy", "denoised"):
        out[images] = {
            "mse_ind_over_mv": mean(METHODS[0], images, "mse") / mean(METHODS[1], images, "mse"),
            "without_worst_1pct_ind_over_mv": mean(METHODS[0], images, "mse_without_worst_1pct")
            / mean(METHODS[1], images, "mse_without_worst_1pct"),
            "worst_1pct_share": {n: mean(n, images, "worst_1pct_share") for n in METHODS},
            "mv_class_share": {
                c: mean(METHODS[1], images, "class_share", c) for c in metrics.CLASSES
            },
            "class_mse_ind_over_mv": {
                c: mean(METHODS[0], images, "class_mse", c)
                / max(mean(METHODS[1], images, "class_mse", c), 1e-30)
                for c in metrics.CLASSES
            },
        }
    return out


def markdown(summary: dict, title: str) -> str:
    from mvpt.compare import metrics

    classes = " / ".join(metrics.CLASSES)
    head = [
        "images", "MSE ind / mv", "without the worst 1 % of pixels: ind / mv",
        "worst 1 % share: ind / mv", f"mv error share: {classes}", f"class MSE ind / mv: {classes}",
    ]  # fmt: skip
    rows = []
    for images in ("noisy", "denoised"):
        s = summary[images]
        rows.append([
            images, f"{s['mse_ind_over_mv']:.2f}", f"{s['without_worst_1pct_ind_over_mv']:.2f}",
            " / ".join(f"{s['worst_1pct_share'][n]:.2f}" for n in METHODS),
            " / ".join(f"{s['mv_class_share'][c]:.2f}" for c in metrics.CLASSES),
            " / ".join(f"{s['class_mse_ind_over_mv'][c]:.2f}" for c in metrics.CLASSES),
        ])  # fmt: skip
    spp = " / ".join(f"{summary['spp'][n]:.0f}" for n in METHODS)
    shares = ", ".join(f"{c} {v:.3f}" for c, v in summary["pixel_share"].items())
    return (
        f"### {title}\n\nspp ind / mv {spp}; pixels per class: {shares} (classes overlap).\n\n"
        + markdown_table(head, rows)
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", required=True)
    ap.add_argument("--rig", required=True)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=4)
    ap.add_argument("--reference-spp", type=int, default=4096)
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument(
        "--multiview", nargs="*", default=[], metavar="KEY=VALUE",
        help="multi-view switches (e.g. unshared_alpha=0.2), named in the results file",
    )  # fmt: skip
    args = ap.parse_args()
    select_backend("llvm")
    from mvpt.compare import equal_time, metrics
    from mvpt.denoise import denoise_views
    from mvpt.integrators import denoiser_features
    from mvpt.job import RenderSettings
    from mvpt.observers import parse_rig
    from mvpt.scene.loader import load_scene

    loaded = load_scene(args.scene)
    # The suite's scenes are FOLDER/scene.xml: named by their folder.
    name = Path(args.scene).parent.name if loaded.name == "scene" else loaded.name
    base = loaded.cameras[0].resized(args.size, args.size)
    observers = [replace(o, pixel_filter="box") for o in parse_rig(args.rig, base)]
    scene = loaded.scene
    cache = CACHE / f"denoise-ref-{name}-{args.rig}-{args.size}-{args.reference_spp}.npz"
    if cache.exists():
        ref = dict(np.load(cache))
    else:
        settings = RenderSettings(method="independent", spp=args.reference_spp, seed=99, quiet=True)
        ref = equal_time.render_one(scene, observers, settings.validate()).images
        CACHE.mkdir(exist_ok=True)
        np.savez(cache, **ref)
    classes = metrics.pixel_classes(scene, observers)
    features = denoiser_features(scene, observers, 64, 5, 1 << 22)
    switches = {k: json.loads(v) for k, v in (kv.split("=", 1) for kv in args.multiview)}
    mv = replace(RenderSettings().multiview, **switches)
    runs: dict[str, list] = {n: [] for n in METHODS}
    for r in range(args.repeats):
        jobs = [
            RenderSettings(
                method=m, time=args.seconds, seed=1000 * r + 1, quiet=True, multiview=mv
            ).validate()
            for m in METHODS
        ]
        if r == 0:
            equal_time.warm_up(scene, observers, jobs)
        for run in equal_time.in_turn(scene, observers, jobs, names=list(METHODS)):
            denoised = denoise_views(run.images, features)
            runs[run.method].append({
                "spp": float(np.mean(list(run.spp.values()))),
                "noisy": errors(run.images, ref, classes, observers),
                "denoised": errors(denoised, ref, classes, observers),
            })  # fmt: skip
            print(run.method, r, runs[run.method][-1]["denoised"]["mse"], flush=True)
    summary = summarise(runs, metrics.pixel_share(classes))
    tag = "".join(f"-{k}{v}" for k, v in switches.items())
    stem = RESULTS / f"denoise-errors-{name}-{args.rig.split(':')[0]}{tag}-llvm"
    Path(f"{stem}.json").write_text(
        json.dumps({"args": vars(args), "summary": summary, "runs": runs}, indent=1)
    )
    title = (
        f"Where the error sits after denoising: {name}, {args.rig}, {args.size} x "
        f"{args.size}, {args.seconds:g} s per method, {args.repeats} repeats"
        + "".join(f", {k} = {v}" for k, v in switches.items())
    )
    Path(f"{stem}.md").write_text(markdown(summary, title))
    print(markdown(summary, title))


if __name__ == "__main__":
    main()
