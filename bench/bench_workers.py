"""Workers on Ray: throughput of ``--workers 2`` (1 thread each) against one
process of 2 threads, the per-pass overheads, and a projection to clusters.

1. After a warm-up (each path's kernels in Dr.Jit's disk cache), the same
   job (same passes, same seeds) rendered in one process with 2
   Dr.Jit threads, then on 2 local workers of 1 thread (mvpt.workers), then
   in one process again (the machine is shared: the two one-process runs
   bracket the workers' run).  Throughput = native samples / seconds of the
   pass loop (the first pass compiles in both; the Ray start, the workers'
   set-up and the driver's finish are counted apart); the images must agree
   to float tolerance.
2. The driver's costs per pass (fetching, merging host-side, adding into
   the renderer per batch) and the workers' idle time per pass.
3. A pass's sums per view at 256x256 and 1024x1024 (one-bin films, and the
   control variate's 4 bins with weight sums), as PassSums and as they
   travel (mvpt.workers.transit), and the driver's merge seconds per MB.
4. On paper, from those numbers: throughput, merge traffic into the driver
   and its load for 8, 64 and 512 workers (assumptions in the output).

    .venv/bin/python bench/bench_workers.py [--spp 64 --pass-spp 8 --resolution 96]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS_DIR, machine_info, machine_line, markdown_table, write_json, write_text

#: The projection's assumptions (docs/workers.md).
VIEWS = 9  # a 3x3 grid
PASS_SPP = 16
NETWORK_BYTES_PER_S = 1.25e9  # 10 Gbit/s into the driver
WORKER_SIZES = (1, 16)  # Dr.Jit threads per worker; the rate assumed linear in them
CLUSTER_WORKERS = (8, 64, 512)


def _job(args, **overrides):
    from mvpt.job import Job

    job = Job(scene=args.scene, rig=args.rig, resolution=(args.resolution, args.resolution))
    return job.with_overrides(spp=args.spp, pass_spp=args.pass_spp, quiet=True, **overrides)


def warm_up(args) -> None:
    """Dr.Jit's kernel cache (~/.drjit) filled with the kernels of both runs:
    a pass with 2 threads, and one alone with 1 (as a worker renders it; the
    LLVM kernels are compiled, and cached, per thread count), so that no run
    below compiles more than it would on a second render."""
    import drjit as dr

    from mvpt import api
    from mvpt.integrators.renderer import Renderer

    settings, _, loaded, _, observers = api._load(_job(args))
    r = Renderer(loaded.scene, observers, settings, None, False, False)
    r.set_motion(None)
    dr.set_thread_count(2)
    for _ in r.passes(False):
        break
    dr.set_thread_count(1)
    r.render_pass_sums(1, args.pass_spp, before=[args.pass_spp])
    dr.set_thread_count(2)


def one_process(args, threads: int) -> tuple[dict, dict]:
    """(images, row) of the job in this process with ``threads`` threads."""
    import drjit as dr

    from mvpt import api
    from mvpt.integrators import render_job

    settings, _, loaded, _, observers = api._load(_job(args))
    dr.set_thread_count(threads)
    loop = {}

    def run(renderer, progress, driver):
        t0 = time.perf_counter()
        renderer.run(False)
        loop["seconds"] = time.perf_counter() - t0
        return None

    t0 = time.perf_counter()
    images, stats = render_job(loaded.scene, observers, settings, run_passes=run)
    wall = time.perf_counter() - t0
    native = sum(o.pixel_count for o in observers) * settings.spp
    row = {"kind": f"one process, {threads} threads", "wall_seconds": wall}
    row |= {"pass_loop_seconds": loop["seconds"], "native_samples": native}
    row["passes"], row["load_average"] = stats["passes"], os.getloadavg()[0]
    return images, row


def on_workers(args, cluster) -> tuple[dict, dict]:
    """(images, row) of the job on the workers of ``cluster`` (a local Ray
    instance, started once: its start is timed apart)."""
    import drjit as dr

    from mvpt import api
    from mvpt.integrators import render_job
    from mvpt.workers.driver import Pool, Workers

    job = _job(args)
    settings, _, loaded, _, observers = api._load(job)
    dr.set_thread_count(2)  # the driver's own (its set-up and finish)
    t0 = time.perf_counter()
    spec = Workers(cluster.workers, None, job.scene, {}, None, ())
    threads = cluster.placements[0].threads
    with Pool(spec, replace(settings, threads=threads), observers, cluster=cluster) as pool:
        images, stats = render_job(loaded.scene, observers, pool.settings, run_passes=pool.run)
    wall = time.perf_counter() - t0
    w = stats["workers"]
    native = sum(o.pixel_count for o in observers) * settings.spp
    row = {"kind": f"{cluster.workers} workers, {threads} thread each", "wall_seconds": wall}
    row |= {"pass_loop_seconds": w["pass_loop_seconds"], "native_samples": native}
    row["passes"], row["load_average"] = stats["passes"], os.getloadavg()[0]
    row["workers"] = w
    return images, row


def max_relative_difference(a: dict, b: dict) -> float:
    import numpy as np

    return max(float(np.max(np.abs(a[n] - b[n]) / np.maximum(np.abs(b[n]), 1e-3))) for n in a)


def sizes(resolution: int, control_variate: bool, threads: int) -> dict:
    """A pass's sums of grid:2x2:0.05 (4 views) at ``resolution``: bytes per
    view as PassSums and in transit, and the driver's seconds per MB to merge
    them (PassSums.merged), add them (Renderer.add_sums), and pack them."""
    import drjit as dr

    from mvpt import api
    from mvpt.integrators.renderer import Renderer
    from mvpt.integrators.sums import PassRecord
    from mvpt.job import Job
    from mvpt.workers.transit import InTransit

    dr.set_thread_count(threads)
    job = Job(scene="cornell-box", rig="grid:2x2:0.05", resolution=(resolution, resolution))
    job = job.with_overrides(spp=2, pass_spp=1, quiet=True)
    job.settings.control_variate = control_variate
    settings, _, loaded, _, observers = api._load(job)
    r = Renderer(loaded.scene, observers, settings, None, False, False)
    r.set_motion(None)
    t0 = time.perf_counter()
    s = r.render_pass_sums(0, 1, before=[])
    pass_seconds = time.perf_counter() - t0
    t0 = time.perf_counter()
    sent = InTransit.of(s)
    pack = time.perf_counter() - t0
    views = len(observers)
    other = replace(s, records=(PassRecord(1, 1, 0.0),))
    t0 = time.perf_counter()
    s.merged(other)
    merge = time.perf_counter() - t0
    t0 = time.perf_counter()
    r.add_sums(s)
    add = time.perf_counter() - t0
    mb = s.nbytes / 1e6
    return {
        "resolution": resolution,
        "control_variate": control_variate,
        "views": views,
        "method": settings.method,
        "sums_bytes_per_view": s.nbytes / views,
        "transit_bytes_per_view": sent.nbytes / views,
        "bytes_per_pixel": s.nbytes / views / resolution**2,
        "transit_bytes_per_pixel": sent.nbytes / views / resolution**2,
        "pass_seconds_1spp": pass_seconds,
        "merge_seconds_per_mb": merge / mb,
        "add_seconds_per_mb": add / mb,
        "pack_seconds_per_mb": pack / mb,
    }


def worker_runs(data: dict) -> list[dict]:
    return [r for r in data["runs"] if "workers" in r]


def ratios(data: dict) -> list[float]:
    """Each workers' run's throughput over the mean of the one-process runs
    before and after it (pass loops)."""
    runs = data["runs"]
    out = []
    for i in range(1, len(runs), 2):
        one = 0.5 * (runs[i - 1]["pass_loop_seconds"] + runs[i + 1]["pass_loop_seconds"])
        out.append(one / runs[i]["pass_loop_seconds"])
    return out


def totals(data: dict) -> dict:
    """The workers' runs' stats summed (per pass: divide by "passes")."""
    keys = ("passes", "fetch_seconds", "merge_seconds", "add_seconds", "batches",
            "worker_seconds", "received_bytes", "sums_bytes")  # fmt: skip
    ws = [r["workers"] for r in worker_runs(data)]
    out = {k: sum(w[k] for w in ws) for k in keys}
    out["idle_seconds"] = sum(w["workers"] * w["pass_loop_seconds"] for w in ws)
    out["idle_seconds"] -= out["worker_seconds"]
    out["native_samples"] = sum(r["native_samples"] for r in worker_runs(data))
    return out


def project(data: dict) -> list[dict]:
    """Throughput, merge traffic and driver load for CLUSTER_WORKERS workers,
    from the measured rate of a 1-thread worker, the measured bytes and
    driver seconds per byte, and the measured fetch seconds per pass (Ray's
    per-result cost, here on one machine) (assumptions: module constants)."""
    t = totals(data)
    rate_1 = t["native_samples"] / t["worker_seconds"]  # per 1-thread worker
    fetch = t["fetch_seconds"] / t["passes"]
    rows = []
    for s in data["sizes"]:
        if s["control_variate"]:
            continue
        pixels = s["resolution"] ** 2 * VIEWS
        transit = s["transit_bytes_per_pixel"] * pixels
        # The driver per pass: receive over the network, merge host-side (the
        # additions into the renderer are one per batch: amortized).
        driver = fetch + transit / NETWORK_BYTES_PER_S + s["merge_seconds_per_mb"] * transit / 1e6
        for threads in WORKER_SIZES:
            pass_seconds = PASS_SPP * pixels / (rate_1 * threads)
            n_star = pass_seconds / driver
            for n in CLUSTER_WORKERS:
                busy = min(n, n_star)
                rows.append(
                    {
                        "resolution": s["resolution"],
                        "threads_per_worker": threads,
                        "workers": n,
                        "pass_seconds": pass_seconds,
                        "transit_mb": transit / 1e6,
                        "driver_seconds_per_pass": driver,
                        "msamples_per_s": busy * PASS_SPP * pixels / pass_seconds / 1e6,
                        "merge_mb_per_s": busy * transit / pass_seconds / 1e6,
                        "driver_load": n / n_star,
                        "driver_bound_from": n_star,
                    }
                )
    return rows


def render_markdown(data: dict) -> str:
    runs, t = data["runs"], totals(data)
    first = runs[0]
    n = t["passes"]
    rs = ratios(data)
    lines = [
        "# Workers on Ray (bench/bench_workers.py)",
        "",
        f"{data['job']}; {first['passes']} passes of {data['pass_spp']} spp, the same passes"
        " and seeds in every run, after a warm-up (kernels in Dr.Jit's disk cache); the"
        " workers' images against the first one-process run's: max relative difference"
        f" {data['max_relative_difference']:.1e}.  The machine is shared with other jobs"
        " (its load average is in the table): one-process runs before, between and after.",
        "",
        "## Throughput: 2 workers of 1 thread against one process of 2 threads",
        "",
        markdown_table(
            ["run", "pass loop s", "Msamples/s", "wall s", "load average"],
            [
                [
                    r["kind"],
                    f"{r['pass_loop_seconds']:.2f}",
                    f"{r['native_samples'] / r['pass_loop_seconds'] / 1e6:.3f}",
                    f"{r['wall_seconds']:.2f}",
                    f"{r['load_average']:.1f}",
                ]
                for r in runs
            ],
        ),
        "Throughput ratio (workers / one process, pass loops; each workers' run against the"
        f" mean of the one-process runs around it): {', '.join(f'{r:.3f}' for r in rs)};"
        f" median {statistics.median(rs):.3f} (target >= 0.9).  Wall seconds of a workers'"
        " run: its workers' start and set-up, the pass loop and the driver's finish; the Ray"
        f" start ({data['ray_start_seconds']:.2f} s) once before them.",
        "",
        f"## Overheads (the {len(rs)} workers' runs, {n} passes)",
        "",
        markdown_table(
            ["what", "seconds"],
            [
                [
                    "Ray start (ray.init, local instance of 2 CPUs)",
                    f"{data['ray_start_seconds']:.2f}",
                ],
                [
                    "workers launched / waited for (scene loaded), per run",
                    " / ".join(
                        f"{statistics.median(r['workers'][k] for r in worker_runs(data)):.2f}"
                        for k in ("launch_seconds", "ready_wait_seconds")
                    ),
                ],
                ["per pass: driver fetching (ray.get)", f"{t['fetch_seconds'] / n:.4f}"],
                ["per pass: driver merging (host)", f"{t['merge_seconds'] / n:.4f}"],
                [
                    "per pass: driver adding into the renderer",
                    f"{t['add_seconds'] / n:.4f} ({t['batches']} batches)",
                ],
                [
                    "per pass: workers idle (first and last passes, round trips)",
                    f"{t['idle_seconds'] / n:.4f}",
                ],
                ["per pass: a worker's pass (mean)", f"{t['worker_seconds'] / n:.3f}"],
            ],
        ),  # fmt: skip
        f"Received {t['received_bytes'] / 1e6:.2f} MB for {t['sums_bytes'] / 1e6:.2f} MB of"
        " pass sums (constant arrays travel as one value).",
        "",
        "## A pass's sums (grid:2x2:0.05, multi-view, per view)",
        "",
        markdown_table(
            [
                "resolution",
                "control variate",
                "MB per view",
                "in transit",
                "B/pixel",
                "merge s/MB",
                "add s/MB",
            ],
            [
                [
                    str(s["resolution"]),
                    "on" if s["control_variate"] else "off",
                    f"{s['sums_bytes_per_view'] / 1e6:.2f}",
                    f"{s['transit_bytes_per_view'] / 1e6:.2f}",
                    f"{s['bytes_per_pixel']:.0f} ({s['transit_bytes_per_pixel']:.0f})",
                    f"{s['merge_seconds_per_mb']:.4f}",
                    f"{s['add_seconds_per_mb']:.4f}",
                ]
                for s in data["sizes"]
            ],
        ),  # fmt: skip
        "## On paper: clusters",
        "",
        f"Assumptions: {VIEWS} views, passes of {PASS_SPP} spp, one-bin films (no control"
        " variate); a worker's rate is the measured 1-thread worker's times its threads"
        " (linear); the driver, per pass, pays the measured fetch seconds of a pass (Ray's"
        f" cost per result), receives the pass at {NETWORK_BYTES_PER_S / 1e9:.2f} GB/s and"
        " merges it at the measured s/MB; its additions into the renderer and its checkpoints"
        " are one per batch (the results there together), amortized.  The driver is the"
        " bottleneck from N* = pass seconds / driver seconds per pass workers on; beyond, the"
        " throughput stays at N* workers'.",
        "",
        markdown_table(
            [
                "resolution",
                "threads/worker",
                "workers",
                "pass s",
                "MB/pass",
                "driver s/pass",
                "Msamples/s",
                "merge MB/s",
                "driver load",
                "N*",
            ],
            [
                [
                    str(p["resolution"]),
                    str(p["threads_per_worker"]),
                    str(p["workers"]),
                    f"{p['pass_seconds']:.2f}",
                    f"{p['transit_mb']:.1f}",
                    f"{p['driver_seconds_per_pass']:.4f}",
                    f"{p['msamples_per_s']:.1f}",
                    f"{p['merge_mb_per_s']:.0f}",
                    f"{p['driver_load']:.2f}" + (" (bound)" if p["driver_load"] > 1 else ""),
                    f"{p['driver_bound_from']:.0f}",
                ]
                for p in data["projection"]
            ],
        ),  # fmt: skip
    ]
    return "\n".join(lines) + machine_line(data["machine"])


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--backend", default="llvm", choices=("llvm", "cuda"))
    p.add_argument("--scene", default="cornell-box")
    p.add_argument("--rig", default="grid:2x2:0.05")
    p.add_argument("--resolution", type=int, default=96)
    p.add_argument("--spp", type=int, default=64)
    p.add_argument("--pass-spp", type=int, default=8)
    p.add_argument("--sizes", type=int, nargs="*", default=[256, 1024])
    p.add_argument("--repeats", type=int, default=3, help="runs on workers (one process: one more)")
    p.add_argument("--stem", default=None)
    args = p.parse_args(argv)
    from mvpt.backend import set_backend

    variant = set_backend(args.backend)
    from mvpt.workers import cluster as ray_cluster

    warm_up(args)
    cluster = ray_cluster.start(2, 1, None)
    try:
        runs, images = [], {}
        for i in range(2 * args.repeats + 1):  # one process first, last and between
            images[i], row = one_process(args, 2) if i % 2 == 0 else on_workers(args, cluster)
            runs.append(row)
    finally:
        cluster.stop()
    data = {
        "job": f"{args.scene}, {args.rig}, {args.resolution}x{args.resolution}, {args.spp} spp",
        "pass_spp": args.pass_spp,
        "ray_start_seconds": cluster.start_seconds,
        "runs": runs,
        "max_relative_difference": max(
            max_relative_difference(images[i], images[0]) for i in range(1, len(runs))
        ),
        "sizes": [sizes(r, cv, 2) for r in args.sizes for cv in (False, True)],
        "machine": machine_info(variant),
    }
    data["projection"] = project(data)
    stem = args.stem or f"workers-{args.backend}"
    write_json(RESULTS_DIR / f"{stem}.json", data)
    text = render_markdown(data)
    write_text(RESULTS_DIR / f"{stem}.md", text)
    print(text)
    return data


if __name__ == "__main__":
    main()
