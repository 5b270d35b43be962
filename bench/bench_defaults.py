"""Is every default switch worth its time?  Each one off against the defaults, at equal time.

For every scene of the suite (``../shared/scenes``) and the built-ins, one rig
(grid:4x4 by default, spacing as in bench_suite), one film size: the default
multi-view render and one variant per switch turned off (or to its other
value), all at equal time in turn (mvpt.compare.equal_time.halves), each as
two independent halves whose difference estimates its MSE without a reference:

    MSE ~ mean((a - b)^2) / 4       (exact in expectation for unbiased estimators)

The ratio MSE(variant) / MSE(default) > 1 says the default wins there.  Both
linear and relative (over the halves' mean squared + 1e-2) MSE, over
``--repeats`` seeds (their geometric mean and spread are reported).  The
views keep each scene's own pixel filter unless ``--pixel-filter`` says
otherwise.

    .venv/bin/python bench/bench_defaults.py --seconds 10
    .venv/bin/python bench/bench_defaults.py --scenes tire cornell-box --seconds 4 --repeats 1

Writes ``defaults-llvm.json`` and ``defaults-llvm.md`` into ``--out-dir``.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

from bench_suite import RIGS, suite_scenes
from common import machine_info, machine_line, markdown_table, select_backend

RESULTS_DIR = Path(__file__).resolve().parent / "results"
#: name -> the settings that differ from the defaults.
VARIANTS = {
    "seen_emission=0": {"seen_emission": 0.0},
    # More of the time for the emission seen directly than the default 0.03, and less.
    "seen_emission=0.1": {"seen_emission": 0.1},
    "seen_emission=0.01": {"seen_emission": 0.01},
    "unshared_paths off": {"multiview": {"unshared_paths": False}},
    "film_strata off": {"film_strata": "off"},
    "vertex_strata off": {"vertex_strata": False},
    "emitter_cv off (seen_emission=0)": {
        "seen_emission": 0.0,
        "emitter_control_variate": False,
    },
    "independent method": {"method": "independent"},
    # The multi-view method choosing from pilots whether to share (mvpt.integrators.choice).
    "share_choice measured": {"share_choice": "measured"},
    # Not a default: every glossy lobe below this alpha left to the independent method.
    "share_min_alpha=0.05": {"multiview": {"share_min_alpha": 0.05}},
    # Lobes sharper than the rig's angle between views shared all the same.
    "share_sharp_lobes on": {"multiview": {"share_sharp_lobes": True}},
    # Not a default: the roulette on the lobes' overlap (paper eqs. 15-17).
    "material_selection on": {"multiview": {"material_selection": True}},
}


def _settings(base, changes: dict):
    from mvpt.job import MultiviewSettings

    changes = dict(changes)
    if "multiview" in changes:
        mv = MultiviewSettings.from_dict(base.multiview)
        changes["multiview"] = replace(mv, **changes["multiview"])
    return replace(base, **changes).validate()


def _mse(a, b) -> tuple[float, float]:
    """(linear, relative) MSE of the mean of two independent halves."""
    import numpy as np

    d2 = (a.astype(np.float64) - b.astype(np.float64)) ** 2 / 4.0
    mean = (a.astype(np.float64) + b.astype(np.float64)) / 2.0
    return float(d2.mean()), float((d2 / (mean**2 + 1e-2)).mean())


def run_scene(
    spec: str, rig: str, size: int, seconds: float, seed: int, pixel_filter: str | None = None
) -> tuple[dict, list[str]]:
    """(per variant its errors and spp, the views' pixel filters)."""
    import numpy as np

    from mvpt.compare.equal_time import halves
    from mvpt.job import RenderSettings
    from mvpt.observers import parse_rig
    from mvpt.scene.loader import load_scene

    loaded = load_scene(spec, {})
    base_obs = replace(loaded.cameras[0], width=size, height=size)
    if pixel_filter:
        base_obs = replace(base_obs, pixel_filter=pixel_filter)
    observers = parse_rig(rig, base_obs)
    filters = sorted({o.pixel_filter for o in observers})
    base = RenderSettings(method="multiview", seed=seed, quiet=True).validate()
    names = ["default", *VARIANTS]
    jobs = [base] + [_settings(base, VARIANTS[n]) for n in VARIANTS]
    pairs = halves(loaded.scene, observers, jobs, seconds)
    out = {}
    for name, (a, b) in zip(names, pairs, strict=True):
        ia = np.stack([a.images[o.name] for o in observers])
        ib = np.stack([b.images[o.name] for o in observers])
        mse, rel = _mse(ia, ib)
        out[name] = {"mse": mse, "relmse": rel, "spp": float(np.mean(list(a.spp.values())) * 2)}
        choices = [h.stats.get("share_choice") for h in (a, b)]
        if all(choices):  # the measured share choice of each half (mvpt.integrators.choice)
            out[name]["share_choice"] = [c["chosen"] for c in choices]
            out[name]["pilot_share"] = [
                c["pilot_seconds"] / h.seconds for c, h in zip(choices, (a, b), strict=True)
            ]
    return out, filters


def _geo(values: list[float]) -> float:
    return math.exp(sum(math.log(v) for v in values) / len(values))


def summarise(results: list[dict]) -> dict:
    """Per variant: MSE(variant) / MSE(default), geometric mean over the repeats and range."""
    out = {}
    for name in VARIANTS:
        lin = [r[name]["mse"] / r["default"]["mse"] for r in results]
        rel = [r[name]["relmse"] / r["default"]["relmse"] for r in results]
        out[name] = {
            "mse_ratio": _geo(lin),
            "mse_ratio_range": [min(lin), max(lin)],
            "relmse_ratio": _geo(rel),
            "relmse_ratio_range": [min(rel), max(rel)],
        }
    return out


def markdown(rows: list[dict], info: dict, seconds: float) -> str:
    lines = [
        "### Default switches at equal time: MSE with the switch off / MSE with the defaults",
        "",
        f"Multi-view method, {seconds:g} s per render as two halves; > 1: the default wins. "
        "Each cell: linear / relative MSE ratio (geometric mean over the repeats).",
        "",
    ]
    table = [
        [r["scene"], r["rig"], str(r["size"]), r.get("pixel_filter", "")]
        + [
            f"{r['ratios'][n]['mse_ratio']:.2f} / {r['ratios'][n]['relmse_ratio']:.2f}"
            for n in VARIANTS
        ]
        for r in rows
    ]
    head = ["scene", "rig", "size", "pixel filter", *VARIANTS]
    lines.append(markdown_table(head, table).rstrip("\n"))
    lines.append(machine_line(info))
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenes", nargs="*", help="scene names (default: all)")
    p.add_argument("--rig", choices=list(RIGS), default="grid")
    p.add_argument("--size", type=int, default=64)
    p.add_argument("--seconds", type=float, default=10.0, help="time per render")
    p.add_argument("--repeats", type=int, default=2, help="seeds per scene")
    p.add_argument("--backend", default="llvm", choices=("llvm", "cuda"))
    p.add_argument("--threads", type=int, help="Dr.Jit CPU threads (default: all cores)")
    p.add_argument("--out-dir", type=Path, default=RESULTS_DIR)
    p.add_argument("--variants", nargs="*", choices=list(VARIANTS), help="default: all")
    p.add_argument("--stem", default="defaults", help="results file name: STEM-BACKEND.*")
    p.add_argument(
        "--pixel-filter", choices=("box", "tent", "gaussian"),
        help="every view's pixel filter (default: each scene's own; bench_suite's are box)",
    )  # fmt: skip
    args = p.parse_args(argv)
    for name in set(VARIANTS) - set(args.variants or VARIANTS):
        del VARIANTS[name]
    variant = select_backend(args.backend)
    if args.threads:
        import drjit as dr

        dr.set_thread_count(args.threads)

    from bench_suite import centre_distance

    rows = []
    for name, spec in suite_scenes(args.scenes).items():
        rig = RIGS[args.rig](centre_distance(spec))
        runs = [
            run_scene(spec, rig, args.size, args.seconds, seed, args.pixel_filter)
            for seed in range(args.repeats)
        ]
        results = [r for r, _ in runs]
        rows.append(
            {
                "scene": name,
                "rig": rig,
                "size": args.size,
                "pixel_filter": "/".join(runs[0][1]),
                "runs": results,
                "ratios": summarise(results),
            }
        )
        cells = ", ".join(
            f"{n} {v['mse_ratio']:.2f}/{v['relmse_ratio']:.2f}"
            for n, v in rows[-1]["ratios"].items()
        )
        print(f"{name} {rig}: {cells}", flush=True)
        # Written after every scene: a long run that stops keeps what it measured.
        info = machine_info(variant)
        args.out_dir.mkdir(parents=True, exist_ok=True)
        stem = f"{args.stem}-{args.backend}"
        data = {"machine": info, "seconds": args.seconds, "rows": rows}
        (args.out_dir / f"{stem}.json").write_text(json.dumps(data, indent=2) + "\n")
        (args.out_dir / f"{stem}.md").write_text(markdown(rows, info, args.seconds))


if __name__ == "__main__":
    main()
