"""Checkpoint cost: seconds and bytes of one checkpoint of a 9-view grid.

Renders one pass of ``grid:3x3:0.05`` on cornell-box (multi-view) at each
resolution, with the default films (one bin, no weight sums) and with the
control variate (2 x 2 bins, weight sums: the largest layout), then times,
each the median of ``--repeats``: ``Renderer.sums()`` (device to host),
``PassSums.save`` (npz, fsync, SHA-256, rename), ``PassSums.load`` (read,
checksum), ``Renderer.add_sums`` (host to device), the previews
(``Renderer.preview`` and the PNGs) and a whole checkpoint
(``mvpt.checkpoint.Checkpoints.write``: sums, save, previews).

    .venv/bin/python bench/bench_checkpoint.py [--resolutions 64 256] [--threads 2]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS_DIR, markdown_table  # noqa: E402


def timed(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def measure(resolution: int, control_variate: bool, repeats: int, threads: int | None) -> dict:
    from mvpt import api
    from mvpt.checkpoint import Checkpoints, job_key
    from mvpt.integrators.renderer import Renderer
    from mvpt.integrators.sums import PassSums
    from mvpt.io import write_png
    from mvpt.job import Job

    job = Job(scene="cornell-box", rig="grid:3x3:0.05", resolution=(resolution, resolution))
    job = job.with_overrides(spp=4, pass_spp=2, quiet=True, threads=threads)
    job.settings.control_variate = control_variate
    settings, _, loaded, animation, observers = api._load(job)
    r = Renderer(loaded.scene, observers, settings, None, False, False)
    r.set_motion(None)
    t0 = time.perf_counter()
    for done in r.passes(False):
        if done == 1:
            break
    pass_seconds = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "checkpoint"
        sums = r.sums()

        def preview_pngs(images):
            for o in observers:
                write_png(Path(tmp) / "views" / f"{o.name}.png", images[o.name])

        def add():
            fresh = Renderer(loaded.scene, observers, settings, None, False, False)
            fresh.set_motion(None)
            fresh.add_sums(sums)

        key = job_key(job, loaded.source, observers, settings, animation)
        checkpoints = Checkpoints(tmp, key, preview=preview_pngs)
        out = {
            "resolution": resolution,
            "views": len(observers),
            "control_variate": control_variate,
            "first_pass_seconds": pass_seconds,
            "sums_bytes": sums.nbytes,
            "sums_seconds": timed(r.sums, repeats),
            "save_seconds": timed(lambda: sums.save(folder), repeats),
            "file_bytes": sum(p.stat().st_size for p in folder.iterdir()),
            "load_seconds": timed(lambda: PassSums.load(folder), repeats),
            "preview_seconds": timed(lambda: preview_pngs(r.preview()), repeats),
            "checkpoint_seconds": timed(lambda: checkpoints.write(r), repeats),
        }
        # add_sums into a fresh renderer (its construction timed apart).
        build = timed(
            lambda: Renderer(loaded.scene, observers, settings, None, False, False).set_motion(
                None
            ),
            repeats,
        )
        out["add_sums_seconds"] = max(timed(add, repeats) - build, 0.0)
    return out


def render_markdown(data: dict) -> str:
    headers = ["resolution", "control variate", "sums MB", "file MB", "sums()", "save", "load"]
    headers += ["add_sums", "previews", "whole checkpoint", "first pass"]
    rows = [
        [
            str(r["resolution"]),
            "on" if r["control_variate"] else "off",
            f"{r['sums_bytes'] / 1e6:.2f}",
            f"{r['file_bytes'] / 1e6:.2f}",
            *(f"{r[k + '_seconds']:.4f}" for k in ("sums", "save", "load", "add_sums")),
            f"{r['preview_seconds']:.4f}",
            f"{r['checkpoint_seconds']:.4f}",
            f"{r['first_pass_seconds']:.2f}",
        ]
        for r in data["rows"]
    ]
    head = (
        "# Checkpoint cost (bench/bench_checkpoint.py)\n\n"
        f"cornell-box, grid:3x3:0.05 (9 views), multi-view, {data['backend']}, threads"
        f" {data['threads'] or 'default'}; medians of {data['repeats']}; seconds.\n\n"
    )
    return head + markdown_table(headers, rows)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--backend", default="llvm", choices=("llvm", "cuda"))
    parser.add_argument("--resolutions", type=int, nargs="+", default=[64, 256])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args(argv)
    from mvpt.backend import set_backend

    set_backend(args.backend)
    rows = [
        measure(res, cv, args.repeats, args.threads)
        for res in args.resolutions
        for cv in (False, True)
    ]
    data = {"backend": args.backend, "threads": args.threads, "repeats": args.repeats}
    data["rows"] = rows
    stem = f"checkpoint-{args.backend}"
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    (RESULTS_DIR / f"{stem}.json").write_text(json.dumps(data, indent=2) + "\n")
    (RESULTS_DIR / f"{stem}.md").write_text(render_markdown(data))
    print(render_markdown(data))
    return data


if __name__ == "__main__":
    main()
