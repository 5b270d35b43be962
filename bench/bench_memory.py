"""Memory: 64 observers at 512x512 with the multi-view method stay under 4 GB.

The multi-view method expands P prefixes into P * K pair lanes; the wavefront is
chunked so that P * K stays below ``wavefront_size`` (2^22 by default), which
bounds the memory whatever the number of observers.  This renders
``grid:8x8:0.02`` (64 views) at 512x512 with 1 spp, in a fresh process per
method, and reports the peak resident set size.

    .venv/bin/python bench/bench_memory.py [--resolution 512] [--grid 8]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS_DIR  # noqa: E402

CHILD = r"""
import json, resource, sys, time
from dataclasses import replace
from mvpt.backend import set_backend
set_backend(sys.argv[1])
import mitsuba as mi
from mvpt.integrators import render_job
from mvpt.job import RenderSettings
from mvpt.observers import parse_rig
from mvpt.scene.builtin import get_builtin
method, res, grid = sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
builtin = get_builtin("cornell-box")
scene = mi.load_dict(builtin.build())
rig = parse_rig(f"grid:{grid}x{grid}:0.02", builtin.camera)
obs = [replace(o, width=res, height=res) for o in rig]
t = time.perf_counter()
images, stats = render_job(scene, obs, RenderSettings(method=method, spp=1, sampler="independent"))
seconds = time.perf_counter() - t
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"method": method, "views": len(obs), "resolution": res, "seconds": seconds,
                  "peak_rss_mib": peak, "paths": stats["paths"],
                  "contributions_per_path": stats.get("contributions_per_path")}))
"""


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--backend", default="llvm", choices=["llvm", "cuda"])
    ap.add_argument("--resolution", type=int, default=512)
    ap.add_argument("--grid", type=int, default=8, help="N for an N x N grid (default 8: 64 views)")
    args = ap.parse_args(argv)
    rows = []
    for method in ("independent", "multiview"):
        out = subprocess.run(
            [
                sys.executable,
                "-c",
                CHILD,
                args.backend,
                method,
                str(args.resolution),
                str(args.grid),
            ],
            check=True,
            capture_output=True,
            text=True,
        )
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        print(rows[-1], flush=True)
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    name = f"memory-{args.backend}"
    (RESULTS_DIR / f"{name}.json").write_text(
        json.dumps({"rows": rows, "limit_mib": 4096}, indent=2)
    )
    lines = [
        f"# Memory: grid:{args.grid}x{args.grid} ({args.grid**2} views) at "
        f"{args.resolution}x{args.resolution}, 1 spp, {args.backend}",
        "",
        "| method | views | seconds | peak RSS (MiB) | under 4 GB |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        ok = "yes" if r["peak_rss_mib"] < 4096 else "NO"
        rss = r["peak_rss_mib"]
        lines.append(f"| {r['method']} | {r['views']} | {r['seconds']:.1f} | {rss:.0f} | {ok} |")
    (RESULTS_DIR / f"{name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
