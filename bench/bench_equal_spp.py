"""Per sample: our independent method against Mitsuba's ``path`` at equal spp.

Equal time (bench_suite) mixes two things: how good a sample is and what it
costs.  This separates them on one cell of the suite whose reference
``bench_suite.py`` has rendered (``bench/cache/suite/SCENE-RIG-SIZE``): every
method renders the same views at the same spp for ``--seeds`` seeds in turn
(the order flips each seed), and the table gives each one's MSE and relative
MSE against the reference (its own noise subtracted, as mvpt compare does)
and its median seconds, all over Mitsuba ``path`` with its ldsampler's.

    .venv/bin/python bench/bench_equal_spp.py --cell tire-grid-256 --spp 16 --views 0 5 10 15
    .venv/bin/python bench/bench_equal_spp.py --cell tire-quilt-256 --spp 4 --seeds 2

Methods: ``path`` with the ldsampler and with the independent sampler (one
``mi.render`` per view), our independent method as it is and with
``film_strata = off`` (the film points then come from Mitsuba's sampler).
Writes ``equal-spp-CELL-SPP-BACKEND.{json,md}`` into ``--out-dir``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from bench_suite import CACHE_DIR
from common import (
    RESULTS_DIR,
    machine_info,
    machine_line,
    markdown_table,
    select_backend,
    write_json,
    write_text,
)

#: name -> (Mitsuba sampler, None) or (None, our settings beyond the defaults).
METHODS = {
    "path (ldsampler)": ("ldsampler", None),
    "path (independent)": ("independent", None),
    "mvpt independent": (None, {}),
    "mvpt independent, film_strata off": (None, {"film_strata": "off"}),
}


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--cell", default="tire-grid-256", help="bench/cache/suite folder")
    p.add_argument("--spp", type=int, default=16)
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--views", type=int, nargs="*", help="view indices (default: all)")
    p.add_argument("--backend", choices=("llvm", "cuda"), default="llvm")
    p.add_argument("--out-dir", type=Path, default=RESULTS_DIR)
    return p.parse_args(argv)


def main(argv=None) -> None:
    args = parse_args(argv)
    variant = select_backend(args.backend)
    import mitsuba as mi

    from mvpt.camera import sensor_dict
    from mvpt.compare import reference
    from mvpt.compare.metrics import view_errors
    from mvpt.integrators import render_job
    from mvpt.job import RenderSettings
    from mvpt.observers import Observer
    from mvpt.scene.loader import load_scene

    base = CACHE_DIR / args.cell / "reference"
    if not (base / "reference.json").is_file():
        scene, rig, size = args.cell.rsplit("-", 2)
        raise SystemExit(
            f"no reference in {base}: render it first with bench/bench_suite.py "
            f"--scenes {scene} --rigs {rig} --sizes {size}"
        )
    ref = reference.load(base)
    key = ref.meta["key"]
    observers = [
        Observer(**{k: tuple(v) if isinstance(v, list) else v for k, v in o.items()})
        for o in key["observers"]
    ]
    if args.views:
        observers = [observers[i] for i in args.views]
    refs = [ref.images[o.name][..., :3] for o in observers]
    halves = [tuple(h[o.name][..., :3] for h in ref.halves) for o in observers]
    scene, depth = load_scene(key["scene"], key["params"]).scene, key["max_depth"]

    def method(sampler, ours):
        if sampler is not None:
            sensors = [mi.load_dict(sensor_dict(o, args.spp, sampler)) for o in observers]
            integrator = mi.load_dict({"type": "path", "max_depth": depth})
            return lambda seed: [
                np.array(mi.render(scene, sensor=s, integrator=integrator, spp=args.spp, seed=seed))
                for s in sensors
            ]

        def render(seed):
            s = RenderSettings(
                method="independent", spp=args.spp, max_depth=depth, seed=seed, quiet=True, **ours
            ).validate()
            images = render_job(scene, observers, s)[0]
            return [images[o.name] for o in observers]

        return render

    runs = {name: method(*m) for name, m in METHODS.items()}
    for run in runs.values():  # warm-up: compiling
        run(10_000)
    errors = {name: [] for name in runs}
    seconds = {name: [] for name in runs}
    for seed in range(args.seeds):
        order = list(runs) if seed % 2 == 0 else list(runs)[::-1]
        for name in order:
            t = time.perf_counter()
            images = runs[name](seed + 1)
            seconds[name].append(time.perf_counter() - t)
            e = [
                view_errors(np.asarray(x)[..., :3], r, h)
                for x, r, h in zip(images, refs, halves, strict=True)
            ]
            errors[name].append([np.mean([v["mse"] for v in e]), np.mean([v["relmse"] for v in e])])

    base_err = np.mean(errors["path (ldsampler)"], axis=0)
    base_s = float(np.median(seconds["path (ldsampler)"]))
    rows, table = [], []
    for name in runs:
        err = np.mean(errors[name], axis=0)
        s = float(np.median(seconds[name]))
        row = {
            "method": name,
            "mse": float(err[0]),
            "relmse": float(err[1]),
            "mse_over_path": float(err[0] / base_err[0]),
            "relmse_over_path": float(err[1] / base_err[1]),
            "seconds": s,
            "seconds_over_path": s / base_s,
            "seconds_all": seconds[name],
        }
        rows.append(row)
        table.append(
            [name, f"{err[0]:.4g} / {err[1]:.4g}", f"{row['mse_over_path']:.2f} / "
             f"{row['relmse_over_path']:.2f}", f"{s:.2f}", f"{row['seconds_over_path']:.2f}"]
        )  # fmt: skip
    machine = machine_info(variant)
    stem = f"equal-spp-{args.cell}-{args.spp}-{args.backend}"
    config = {"cell": args.cell, "spp": args.spp, "seeds": args.seeds, "views": args.views}
    write_json(args.out_dir / f"{stem}.json", {"config": config, "rows": rows, "machine": machine})
    views = "all" if not args.views else ", ".join(map(str, args.views))
    text = (
        f"### Equal spp: {args.cell}, {args.spp} spp, views {views}, {args.seeds} seeds\n\n"
        "MSE over the reference's own noise, mean of the seeds; ratios over Mitsuba `path` "
        "with its ldsampler (< 1: lower error, less time).\n\n"
        + markdown_table(
            ["method", "MSE / relMSE", "over path (ldsampler)", "median s", "s over path"], table
        )
        + "\n"
        + machine_line(machine)
        + "\n"
    )
    write_text(args.out_dir / f"{stem}.md", text)
    print(text)


if __name__ == "__main__":
    main()
