"""Adaptive sampling: error against time, with and without, multi-view (paper Fig. 11).

For each scene (cornell-glossy and cornell-moving-cubes, the latter static:
adaptive sampling of animations is not available yet) with ``grid:3x3:0.05``,
the multi-view method renders for a few wall-time budgets with uniform
sampling and with ``adaptive=True``.  Errors are against a two-half
independent reference (noise-corrected linear MSE, and relative MSE).  Also
reported: the share of the wall time spent in the adaptive sampler itself
(error estimates and sample maps).

    .venv/bin/python bench/bench_adaptive.py [--resolution 64] [--budgets 4 8 16]
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS_DIR, machine_info, select_backend, write_json  # noqa: E402

SCENES = ("cornell-glossy", "cornell-moving-cubes")


def _stack(images, observers):
    return np.stack([images[o.name] for o in observers])


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--backend", default="llvm", choices=["llvm", "cuda"])
    ap.add_argument("--resolution", type=int, default=64)
    ap.add_argument("--budgets", type=float, nargs="+", default=[4.0, 8.0, 16.0])
    ap.add_argument("--reference-spp", type=int, default=576)
    args = ap.parse_args(argv)
    variant = select_backend(args.backend)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import mitsuba as mi

    from mvpt.integrators import render_job
    from mvpt.job import RenderSettings
    from mvpt.observers import parse_rig
    from mvpt.scene.builtin import get_builtin

    rows = []
    fig, axes = plt.subplots(1, len(SCENES), figsize=(5 * len(SCENES), 4))
    for ax, name in zip(np.atleast_1d(axes), SCENES, strict=True):
        builtin = get_builtin(name)
        scene = mi.load_dict(builtin.build())
        base = replace(builtin.camera, width=args.resolution, height=args.resolution)
        observers = parse_rig("grid:3x3:0.05", base)
        halves = []
        for seed in (1000, 2000):
            ref_settings = RenderSettings(spp=args.reference_spp, seed=seed)
            halves.append(_stack(render_job(scene, observers, ref_settings)[0], observers))
        ref = 0.5 * (halves[0] + halves[1])
        ref_var = float(np.mean((halves[0] - halves[1]) ** 2) / 4)
        for adaptive in (False, True):
            # Warm-up (JIT compilation is not timed).
            render_job(
                scene, observers, RenderSettings(method="multiview", time=0.5, adaptive=adaptive)
            )
            curve = []
            for budget in args.budgets:
                settings = RenderSettings(
                    method="multiview", time=budget, adaptive=adaptive, seed=7
                )
                images, stats = render_job(scene, observers, settings)
                x = _stack(images, observers)
                mse = float(np.mean((x - ref) ** 2)) - ref_var
                rel = float(np.mean((x - ref) ** 2 / (ref**2 + 1e-2)))
                sampler_s = stats.get("adaptive_sampling", {}).get("sampler_seconds", 0.0)
                seconds = float(sum(stats["seconds_split"].values())) + sampler_s
                row = {
                    "scene": name,
                    "adaptive": adaptive,
                    "budget_s": budget,
                    "passes": stats["passes"],
                    "spp": float(np.mean(list(stats["spp"].values()))),
                    "rmse": float(np.sqrt(max(mse, 0.0))),
                    "rel_mse": rel,
                    "sampler_share": sampler_s / seconds if seconds > 0 else 0.0,
                }
                rows.append(row)
                curve.append(row)
                print(row, flush=True)
            label = "adaptive" if adaptive else "uniform"
            ax.loglog([r["budget_s"] for r in curve], [r["rmse"] for r in curve], "o-", label=label)
        ax.set_title(f"{name}, grid:3x3:0.05, {args.resolution}x{args.resolution}")
        ax.set_xlabel("seconds")
        ax.set_ylabel("RMSE (linear, noise-corrected)")
        ax.legend()
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(RESULTS_DIR / f"adaptive-{args.backend}.png", dpi=100)
    write_json(
        RESULTS_DIR / f"adaptive-{args.backend}.json",
        {"rows": rows, "machine": machine_info(variant), "reference_spp": args.reference_spp},
    )
    lines = [
        f"# Adaptive sampling, multi-view, grid:3x3:0.05 at {args.resolution}x{args.resolution}"
        f" ({args.backend})",
        "",
        "cornell-moving-cubes is rendered static (adaptive + animation is not available yet).",
        "RMSE: linear, reference noise removed; relMSE: (x - ref)^2 / (ref^2 + 0.01).",
        "",
        "| scene | sampling | budget s | passes | mean spp | RMSE | relMSE | sampler share |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['scene']} | {'adaptive' if r['adaptive'] else 'uniform'} | {r['budget_s']:g} |"
            f" {r['passes']} | {r['spp']:.1f} | {r['rmse']:.5f} | {r['rel_mse']:.5f} |"
            f" {100 * r['sampler_share']:.1f} % |"
        )
    (RESULTS_DIR / f"adaptive-{args.backend}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
