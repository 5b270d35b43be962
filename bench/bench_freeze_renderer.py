"""mvpt's renderer with its chunk kernels frozen (``freeze_kernels``) or traced each pass.

Each configuration (scene, rig, size, method) renders ``--passes`` passes of
``--pass-spp`` spp with ``freeze_kernels`` off and on, pass by pass; the steady
seconds of a pass are the median of the passes after the first two (the first
traces and compiles, or records; the second records the other half film).
Also: the multi-view cost of a path against the independent method's
(seconds per path, steady), and whether the two images are the same.

    .venv/bin/python bench/bench_freeze_renderer.py                       # the default grid
    .venv/bin/python bench/bench_freeze_renderer.py --scenes cornell-box --rigs stereo

Writes ``freeze-renderer-llvm.json`` and ``.md`` into ``--out-dir``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from dataclasses import replace
from pathlib import Path

from common import machine_info, machine_line, select_backend

ROOT = Path(__file__).resolve().parent.parent
SUITE = ROOT.parent / "shared" / "scenes"


def scene_spec(name: str) -> str:
    xml = SUITE / name / "scene.xml"
    return str(xml) if xml.is_file() else name


def run(job, freeze: bool, passes: int) -> dict:
    """``passes`` passes rendered one at a time: their seconds, paths, the images."""
    import numpy as np

    from mvpt import api
    from mvpt.integrators.renderer import Renderer
    from mvpt.kernels import kernel_log

    settings, _, loaded, _, observers = api._load(job)
    settings = replace(settings, freeze_kernels=freeze)
    with kernel_log() as log:
        r = Renderer(loaded.scene, observers, settings, None, False, False)
        seconds = []
        t = time.perf_counter()
        for _ in r.passes():
            now = time.perf_counter()
            seconds.append(now - t)
            t = now
        images, stats = r.finish()
    steady = statistics.median(seconds[2:])
    return {
        "seconds": seconds,
        "steady": steady,
        "paths_per_pass": stats["paths"] / len(seconds),
        "compile_seconds": log.compile_seconds,
        "frozen": stats.get("frozen"),
        "images": np.stack([images[o.name] for o in observers]),
    }


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenes", default="bistro-chalice,tire,cornell-box")
    p.add_argument("--rigs", default="stereo:0.065,grid:4x4:0.27")
    p.add_argument("--sizes", default="64")
    p.add_argument("--methods", default="independent,multiview")
    p.add_argument("--pass-spp", type=int, default=4)
    p.add_argument("--passes", type=int, default=6)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--backend", default="llvm", choices=("llvm", "cuda"))
    p.add_argument("--out-dir", type=Path, default=ROOT / "bench" / "results")
    p.add_argument("--stem", default=None, help="file name stem (default freeze-renderer-BACKEND)")
    args = p.parse_args(argv)
    variant = select_backend(args.backend)
    import drjit as dr
    import numpy as np

    from mvpt.job import Job, RenderSettings

    dr.set_thread_count(args.threads)
    rows = []
    for scene in args.scenes.split(","):
        for rig in args.rigs.split(","):
            for size in (int(s) for s in args.sizes.split(",")):
                for method in args.methods.split(","):
                    settings = RenderSettings(
                        method=method, spp=args.pass_spp * args.passes, pass_spp=args.pass_spp,
                        quiet=True, threads=args.threads,
                    )  # fmt: skip
                    job = Job(scene=scene_spec(scene), rig=rig, resolution=(size, size),
                              settings=settings)  # fmt: skip
                    res = {f: run(job, f, args.passes) for f in (False, True)}
                    a, b = res[False]["images"], res[True]["images"]
                    row = {
                        "scene": scene, "rig": rig, "size": size, "method": method,
                        "plain": {k: v for k, v in res[False].items() if k != "images"},
                        "frozen": {k: v for k, v in res[True].items() if k != "images"},
                        "max_abs_diff": float(np.max(np.abs(a - b))),
                        "mean": float(np.mean(a)),
                    }  # fmt: skip
                    rows.append(row)
                    print(
                        f"{scene} {rig} {size} {method}: plain {row['plain']['steady']:.3f} s, "
                        f"frozen {row['frozen']['steady']:.3f} s, diff {row['max_abs_diff']:.2e}",
                        flush=True,
                    )
    info = machine_info(variant)
    result = {"machine": info, "args": {k: str(v) for k, v in vars(args).items()}, "rows": rows}
    args.out_dir.mkdir(parents=True, exist_ok=True)
    stem = args.stem or f"freeze-renderer-{args.backend}"
    (args.out_dir / f"{stem}.json").write_text(json.dumps(result, indent=2) + "\n")
    md = [
        f"### mvpt's renderer, chunk kernels frozen or traced: {args.pass_spp} spp a pass, "
        f"steady seconds per pass (median of passes 3-{args.passes})",
        "",
        "| scene | rig | size | method | plain s | frozen s | frozen/plain "
        "| recordings | max abs diff |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        f = r["frozen"]
        md.append(
            f"| {r['scene']} | {r['rig']} | {r['size']} | {r['method']} "
            f"| {r['plain']['steady']:.3f} | {f['steady']:.3f} "
            f"| {f['steady'] / r['plain']['steady']:.2f} "
            f"| {(f['frozen'] or {}).get('recordings', '-')} | {r['max_abs_diff']:.1e} |"
        )
    by = {(r["scene"], r["rig"], r["size"], r["method"]): r for r in rows}
    cost = []
    for (scene, rig, size, method), r in by.items():
        ind = by.get((scene, rig, size, "independent"))
        if method != "multiview" or ind is None:
            continue
        per = {
            k: (r[k]["steady"] / r[k]["paths_per_pass"])
            / (ind[k]["steady"] / ind[k]["paths_per_pass"])
            for k in ("plain", "frozen")
        }
        cost.append(f"| {scene} | {rig} | {size} | {per['plain']:.2f} | {per['frozen']:.2f} |")
    if cost:
        md += [
            "",
            "Seconds per multi-view path / seconds per independent path (steady):",
            "",
            "| scene | rig | size | plain | frozen |",
            "|---|---|---|---|---|",
            *cost,
        ]
    md += ["", machine_line(info)]
    (args.out_dir / f"{stem}.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
