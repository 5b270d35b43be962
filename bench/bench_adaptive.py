"""Adaptive sampling: error against time, with and without, multi-view (paper Fig. 11).

For each scene (cornell-glossy and cornell-moving-cubes, the latter static:
adaptive sampling of animations is not available yet) with ``grid:3x3:0.05``,
the multi-view method renders for a few wall-time budgets with uniform
sampling and with ``adaptive=True``, the two at equal time through
:mod:`mvpt.compare.equal_time` (one untimed warm-up pass each, then, per
budget, both in turn, a pass of each at a time).  Errors are against a
two-half independent reference (noise-corrected linear MSE, and relative
MSE).  Also reported: the share of the wall time spent in the adaptive
sampler itself (error estimates and sample maps).

    .venv/bin/python bench/bench_adaptive.py [--resolution 64] [--budgets 4 8 16]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS_DIR, load_builtin, machine_info, select_backend, write_json  # noqa: E402

SCENES = ("cornell-glossy", "cornell-moving-cubes")
RIG = "grid:3x3:0.05"
REFERENCE_SEEDS = (1000, 2000)
SEED = 7


def _stack(images, observers):
    return np.stack([images[o.name] for o in observers])


def _row(name, adaptive, budget, run, observers, ref, ref_var) -> dict:
    x = _stack(run.images, observers)
    stats = run.stats
    mse = float(np.mean((x - ref) ** 2)) - ref_var
    sampler_s = stats.get("adaptive_sampling", {}).get("sampler_seconds", 0.0)
    seconds = float(sum(stats["seconds_split"].values())) + sampler_s
    return {
        "scene": name,
        "adaptive": adaptive,
        "budget_s": budget,
        "passes": stats["passes"],
        "spp": float(np.mean(list(stats["spp"].values()))),
        "rmse": float(np.sqrt(max(mse, 0.0))),
        "rel_mse": float(np.mean((x - ref) ** 2 / (ref**2 + 1e-2))),
        "sampler_share": sampler_s / seconds if seconds > 0 else 0.0,
    }


def run_scene(name: str, args) -> list[dict]:
    """Rows of one scene: uniform then adaptive, each over the budgets."""
    from mvpt.compare import equal_time
    from mvpt.job import RenderSettings

    _, scene, observers = load_builtin(name, RIG, args.resolution)
    halves = []
    for seed in REFERENCE_SEEDS:
        half = RenderSettings(method="independent", spp=args.reference_spp, seed=seed, quiet=True)
        halves.append(_stack(equal_time.render_one(scene, observers, half).images, observers))
    ref = 0.5 * (halves[0] + halves[1])
    ref_var = float(np.mean((halves[0] - halves[1]) ** 2) / 4)

    def jobs(budget: float) -> list[RenderSettings]:
        return [
            RenderSettings(method="multiview", time=budget, adaptive=a, seed=SEED, quiet=True)
            for a in (False, True)
        ]

    equal_time.warm_up(scene, observers, jobs(args.budgets[0]))
    rows = {False: [], True: []}
    for budget in args.budgets:
        runs = equal_time.in_turn(scene, observers, jobs(budget))
        for adaptive, run in zip((False, True), runs, strict=True):
            rows[adaptive].append(_row(name, adaptive, budget, run, observers, ref, ref_var))
            print(rows[adaptive][-1], flush=True)
    return rows[False] + rows[True]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--backend", default="llvm", choices=["llvm", "cuda"])
    ap.add_argument("--resolution", type=int, default=64)
    ap.add_argument("--budgets", type=float, nargs="+", default=[4.0, 8.0, 16.0])
    ap.add_argument("--reference-spp", type=int, default=576)
    ap.add_argument("--out-dir", type=Path, default=RESULTS_DIR, help="where results go")
    args = ap.parse_args(argv)
    variant = select_backend(args.backend)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = []
    fig, axes = plt.subplots(1, len(SCENES), figsize=(5 * len(SCENES), 4))
    for ax, name in zip(np.atleast_1d(axes), SCENES, strict=True):
        scene_rows = run_scene(name, args)
        rows += scene_rows
        for adaptive, label in ((False, "uniform"), (True, "adaptive")):
            curve = [r for r in scene_rows if r["adaptive"] == adaptive]
            ax.loglog([r["budget_s"] for r in curve], [r["rmse"] for r in curve], "o-", label=label)
        ax.set_title(f"{name}, {RIG}, {args.resolution}x{args.resolution}")
        ax.set_xlabel("seconds")
        ax.set_ylabel("RMSE (linear, noise-corrected)")
        ax.legend()
    args.out_dir.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(args.out_dir / f"adaptive-{args.backend}.png", dpi=100)
    write_json(
        args.out_dir / f"adaptive-{args.backend}.json",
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
    (args.out_dir / f"adaptive-{args.backend}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
