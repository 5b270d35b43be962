"""mvpt's renderer with its chunk kernels frozen (``freeze_kernels``) or traced each pass.

Each configuration (scene, rig, size, method) renders ``--passes`` passes of
``--pass-spp`` spp with ``freeze_kernels`` off and on, a pass of each in turn
(one scene, two renderers); the steady seconds of a pass are the median of
the passes after the first two (the first traces and compiles, or records;
the second records the other half film).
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


def run(job, passes: int) -> dict:
    """Two renderers of one loaded scene, freeze_kernels off and on, ``passes``
    passes each, a pass of each in turn (both see the same machine load):
    their seconds per pass, paths, compile seconds, images."""
    import numpy as np

    from mvpt import api
    from mvpt.integrators.renderer import Renderer
    from mvpt.kernels import kernel_log

    settings, _, loaded, _, observers = api._load(job)
    out = {}
    renderers = {}
    for freeze in (False, True):
        s = replace(settings, freeze_kernels=freeze)
        renderers[freeze] = Renderer(loaded.scene, observers, s, None, False, False)
        out[freeze] = {"seconds": [], "compile_seconds": 0.0}
    runs = {f: r.passes() for f, r in renderers.items()}
    for _ in range(passes):
        for freeze, run_ in runs.items():
            with kernel_log() as log:
                t = time.perf_counter()
                next(run_)
                out[freeze]["seconds"].append(time.perf_counter() - t)
            out[freeze]["compile_seconds"] += log.compile_seconds
    for freeze, r in renderers.items():
        images, stats = r.finish()
        o = out[freeze]
        o["steady"] = statistics.median(o["seconds"][2:])
        o["paths_per_pass"] = stats["paths"] / len(o["seconds"])
        o["frozen"] = stats.get("frozen")
        o["images"] = np.stack([images[v.name] for v in observers])
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenes", default="bistro-chalice,tire,cornell-box")
    p.add_argument("--rigs", default="stereo:0.065,grid:4x4:0.27")
    p.add_argument("--sizes", default="64")
    p.add_argument(
        "--extra",
        default="bistro-chalice@stereo:0.065@256",
        help="more configurations, SCENE@RIG@SIZE, comma-separated ('' for none)",
    )
    p.add_argument("--methods", default="independent,multiview")
    p.add_argument("--pass-spp", type=int, default=4)
    p.add_argument("--passes", type=int, default=5)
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
    configs = [
        (scene, rig, int(size))
        for scene in args.scenes.split(",")
        for rig in args.rigs.split(",")
        for size in args.sizes.split(",")
    ]
    configs += [
        (c.split("@")[0], c.split("@")[1], int(c.split("@")[2])) for c in args.extra.split(",") if c
    ]
    rows = []
    for scene, rig, size in configs:
        for method in args.methods.split(","):
            settings = RenderSettings(
                method=method, spp=args.pass_spp * args.passes, pass_spp=args.pass_spp,
                quiet=True, threads=args.threads,
            )  # fmt: skip
            job = Job(scene=scene_spec(scene), rig=rig, resolution=(size, size), settings=settings)
            res = run(job, args.passes)
            a, b = res[False]["images"], res[True]["images"]
            row = {
                "scene": scene, "rig": rig, "size": size, "method": method,
                "plain": {k: v for k, v in res[False].items() if k != "images"},
                "frozen": {k: v for k, v in res[True].items() if k != "images"},
                "max_abs_diff": float(np.max(np.abs(a - b))),
                "max_rel_diff": float(np.max(np.abs(a - b) / np.maximum(np.abs(a), 1e-3))),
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
    md = render_markdown(result)
    (args.out_dir / f"{stem}.md").write_text(md)
    print(md)


def render_markdown(result: dict) -> str:
    """The results file's Markdown (tests/test_bench.py: reproduced from the JSON)."""
    args, rows = result["args"], result["rows"]
    md = [
        f"### mvpt's renderer, chunk kernels frozen or traced: {args['pass_spp']} spp a pass, "
        f"steady seconds per pass (median of passes 3-{args['passes']})",
        "",
        "Plain and frozen renderers of one scene, a pass of each in turn.",
        "",
        "| scene | rig | size | method | plain s | frozen s | frozen/plain "
        "| recordings / launches | max abs diff | max rel diff |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        f, fz = r["frozen"], r["frozen"]["frozen"] or {}
        md.append(
            f"| {r['scene']} | {r['rig']} | {r['size']} | {r['method']} "
            f"| {r['plain']['steady']:.3f} | {f['steady']:.3f} "
            f"| {f['steady'] / r['plain']['steady']:.2f} "
            f"| {fz.get('recordings', '-')} / {fz.get('launches', '-')} "
            f"| {r['max_abs_diff']:.1e} | {r['max_rel_diff']:.1e} |"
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
            "Seconds per multi-view path / seconds per independent path (steady; the same"
            " freezing on both sides):",
            "",
            "| scene | rig | size | plain | frozen |",
            "|---|---|---|---|---|",
            *cost,
        ]
    md += ["", machine_line(result["machine"])]
    return "\n".join(md) + "\n"


if __name__ == "__main__":
    main()
