"""Does Dr.Jit's ``@dr.freeze`` remove the tracing cost of a launch?  (Issue 27.)

Mitsuba's own ``path`` integrator on one view of a scene, a few spp a launch,
plain and under ``dr.freeze`` (kernel recording and replay: the Python that
builds the kernel runs once, later calls replay it), timed launch by launch.
Our renderer is not frozen yet: this measures what freezing would remove on a
scene of many BSDFs.

    .venv/bin/python bench/bench_freeze.py                     # bistro-chalice, 64x64, 4 spp
    .venv/bin/python bench/bench_freeze.py --scene cornell-box --size 256

Writes ``freeze-llvm.json`` and ``freeze-llvm.md`` into ``--out-dir``.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

from common import machine_info, machine_line, select_backend

ROOT = Path(__file__).resolve().parent.parent
SUITE = ROOT.parent / "shared" / "scenes"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default="bistro-chalice", help="a suite folder or a built-in name")
    p.add_argument("--size", type=int, default=64)
    p.add_argument("--spp", type=int, default=4)
    p.add_argument("--launches", type=int, default=8)
    p.add_argument("--backend", default="llvm", choices=("llvm", "cuda"))
    p.add_argument("--out-dir", type=Path, default=ROOT / "bench" / "results")
    args = p.parse_args()
    variant = select_backend(args.backend)
    import drjit as dr
    import mitsuba as mi

    from mvpt.camera import sensor_dict
    from mvpt.scene.loader import load_scene

    xml = SUITE / args.scene / "scene.xml"
    loaded = load_scene(str(xml) if xml.is_file() else args.scene, {})
    observer = replace(loaded.cameras[0], width=args.size, height=args.size)
    scene = loaded.scene
    sensor = mi.load_dict(sensor_dict(observer, args.spp, "independent"))
    integrator = mi.load_dict({"type": "path", "max_depth": 8})

    def launch(scene, sensor, integrator, seed):
        return mi.render(scene, sensor=sensor, integrator=integrator, spp=args.spp, seed=seed)

    rows, means = {}, {}
    for name, f in (("plain", launch), ("frozen", dr.freeze(launch))):
        seconds = []
        for i in range(args.launches):
            t0 = time.perf_counter()
            image = f(scene, sensor, integrator, mi.UInt32(i))
            dr.eval(image)
            dr.sync_thread()
            seconds.append(time.perf_counter() - t0)
        rows[name] = seconds
        means[name] = float(dr.mean(image, axis=None).array[0])
    # The first two launches trace (and, frozen, record); the rest are what a pass costs.
    steady = {k: min(v[2:]) for k, v in rows.items()}
    info = machine_info(variant)
    result = {"machine": info, "args": {k: str(v) for k, v in vars(args).items()},
              "seconds": rows, "steady_seconds": steady, "image_means": means}  # fmt: skip
    args.out_dir.mkdir(parents=True, exist_ok=True)
    stem = f"freeze-{args.backend}"
    (args.out_dir / f"{stem}.json").write_text(json.dumps(result, indent=2) + "\n")
    md = [
        f"### `dr.freeze` on Mitsuba's path: {args.scene}, {args.size}x{args.size}, "
        f"{args.spp} spp a launch",
        "",
        "| | launch seconds (each) | steady (min of 3rd on) | image mean |",
        "|---|---|---|---|",
        *(
            f"| {k} | {' '.join(f'{s:.3f}' for s in v)} | {steady[k]:.3f} | {means[k]:.6f} |"
            for k, v in rows.items()
        ),
        "",
        f"Frozen / plain, steady: {steady['frozen'] / steady['plain']:.2f}.",
        machine_line(info),
    ]
    (args.out_dir / f"{stem}.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
