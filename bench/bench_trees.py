"""Two source trees of mvpt timed against each other on the same renders.

For a refactor that must not change speed: each case renders in a fresh
process of each tree in turn (A, B, A, B, ...), every process one untimed
render (it compiles or loads the kernels) and then timed ones, so both trees
meet the same machine load.  The figure is the ratio of medians, B / A, of each render's time less
the kernels it compiled.

    .venv/bin/python bench/bench_trees.py OLD_TREE NEW_TREE --out-dir bench/results/refactor

Each tree is a checkout of this repository (``git worktree add /tmp/old REV``);
the renders are the same seeds, so their images are compared as well.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

from common import machine_info, machine_line

#: (name, scene, rig, method, multi-view options, spp); 128x128 each view.
CASES = [
    ("stereo multiview", "cornell-box", "stereo:0.065", "multiview", {}, 32),
    ("3x3 multiview", "cornell-box", "grid:3x3:0.05", "multiview", {}, 16),
    ("3x3 staged", "cornell-box", "grid:3x3:0.05", "multiview", {"fused_max_members": 0}, 16),
    ("5x5 multiview", "cornell-box", "grid:5x5:0.05", "multiview", {}, 4),
    ("glossy 3x3 multiview", "cornell-glossy", "grid:3x3:0.05", "multiview", {}, 8),
    ("3x3 independent", "cornell-box", "grid:3x3:0.05", "independent", {}, 16),
    ("frames multiview", "cornell-moving-cubes", "frames:4:24:2", "multiview", {}, 16),
]  # fmt: skip

#: What one process runs: the case's renders, printed as one JSON line.
CHILD = """
import json, sys, time
from dataclasses import replace
import numpy as np
from mvpt.backend import set_backend
set_backend("llvm")
import drjit as dr
import mitsuba as mi
from mvpt.integrators import render_job
from mvpt.job import RenderSettings
from mvpt.observers import parse_rig
from mvpt.scene.builtin import get_builtin

scene_name, rig, method, options, spp, reps = json.loads(sys.argv[1])
b = get_builtin(scene_name)
observers = [replace(o, width=128, height=128) for o in parse_rig(rig, b.camera)]
scene = mi.load_dict(b.build())
animation = b.animation() if b.animation else None
settings = RenderSettings(method=method, spp=spp, seed=1, multiview=options, quiet=True)
dr.set_flag(dr.JitFlag.KernelHistory, True)
render_job(scene, observers, settings, animation=animation)
dr.kernel_history()
seconds, compile_seconds, means = [], [], []
for r in range(reps):
    t = time.perf_counter()
    images, stats = render_job(scene, observers, replace(settings, seed=2 + r), animation=animation)
    seconds.append(time.perf_counter() - t)
    jit = [h for h in dr.kernel_history() if h.get("type") == dr.KernelType.JIT]
    ms = sum(h.get("codegen_time", 0) + h.get("backend_time", 0) for h in jit)
    # Trees with mvpt.kernels read the history themselves and report it.
    compile_seconds.append(stats.get("compile_seconds", ms / 1000))
    means.append(float(np.mean([images[o.name].mean() for o in observers])))
print(json.dumps({"seconds": seconds, "compile_seconds": compile_seconds, "means": means}))
"""


def run_case(tree: Path, case, reps: int) -> dict:
    _, scene, rig, method, options, spp = case
    env = {**os.environ, "PYTHONPATH": str(tree)}
    arg = json.dumps([scene, rig, method, options, spp, reps])
    out = subprocess.run(
        [sys.executable, "-c", CHILD, arg], env=env, cwd=tree, capture_output=True, text=True
    )
    if out.returncode != 0:
        raise SystemExit(f"{tree}: {case[0]} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("tree_a", type=Path, help="baseline tree (e.g. before a refactor)")
    p.add_argument("tree_b", type=Path, help="the tree to compare")
    p.add_argument("--rounds", type=int, default=2, help="processes per tree and case")
    p.add_argument("--reps", type=int, default=2, help="timed renders per process")
    p.add_argument("--cases", nargs="*", help="case names (default: all)")
    p.add_argument("--out-dir", type=Path, help="write trees.json and trees.md here")
    args = p.parse_args()

    rows = []
    for case in [c for c in CASES if not args.cases or c[0] in args.cases]:
        runs = {"a": [], "b": []}
        for _ in range(args.rounds):
            for key, tree in (("a", args.tree_a), ("b", args.tree_b)):
                runs[key].append(run_case(tree.resolve(), case, args.reps))
        # A render's own time: its wall time less the kernels it compiled (a
        # process can trace a kernel the disk cache has not seen, in either tree).
        sec = {
            k: [s - c for r in v for s, c in zip(r["seconds"], r["compile_seconds"], strict=True)]
            for k, v in runs.items()
        }
        compiled = {k: sum(c for r in v for c in r["compile_seconds"]) for k, v in runs.items()}
        mean = {k: statistics.fmean(m for r in v for m in r["means"]) for k, v in runs.items()}
        med = {k: statistics.median(v) for k, v in sec.items()}
        rows.append(
            {
                "case": case[0],
                "seconds_a": sec["a"],
                "seconds_b": sec["b"],
                "median_a": med["a"],
                "median_b": med["b"],
                "ratio_b_over_a": med["b"] / med["a"],
                "compile_seconds_a": compiled["a"],
                "compile_seconds_b": compiled["b"],
                "image_mean_a": mean["a"],
                "image_mean_b": mean["b"],
            }
        )
        print(
            f"{case[0]:24s} A {med['a']:6.2f} s  B {med['b']:6.2f} s  B/A {med['b'] / med['a']:.3f}"
        )

    if args.out_dir:
        args.out_dir.mkdir(parents=True, exist_ok=True)
        result = {"tree_a": str(args.tree_a), "tree_b": str(args.tree_b), "rows": rows}
        (args.out_dir / "trees.json").write_text(json.dumps(result, indent=2) + "\n")
        lines = [
            f"### Two trees: A = `{args.tree_a}`, B = `{args.tree_b}`",
            "",
            f"128x128 per view, seeds fixed; {args.rounds} fresh processes per tree and case "
            f"in turn, {args.reps} timed renders each after an untimed one. Seconds: a "
            "render's wall time less the kernels it compiled (a fresh process may trace a "
            "kernel variant the disk cache has not seen); compiled: those seconds in all.",
            "",
            "| case | A median s | B median s | B / A | compiled A s | compiled B s "
            "| image mean A | image mean B |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in rows:
            lines.append(
                f"| {r['case']} | {r['median_a']:.2f} | {r['median_b']:.2f} | "
                f"{r['ratio_b_over_a']:.3f} | {r['compile_seconds_a']:.1f} | "
                f"{r['compile_seconds_b']:.1f} | {r['image_mean_a']:.5f} | "
                f"{r['image_mean_b']:.5f} |"
            )
        lines.append(machine_line(machine_info()))
        (args.out_dir / "trees.md").write_text("\n".join(lines))


if __name__ == "__main__":
    main()
