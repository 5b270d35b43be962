"""Scale in the number of views: sphere and hemisphere rigs of K cameras around an object.

K cameras on a Fibonacci sphere or hemisphere (equal-area points, every camera
looking at the object's centre) render one scene of the suite (``tire`` by
default: the tire's bounding-box centre, radius about the base camera's
distance) with the multi-view method, each configuration in a process of its
own (so that its peak RSS is its own), after an untimed warm-up render at
32x32 that compiles the kernels.  Recorded per configuration: seconds (render
seconds: less kernel compilation), contributions per path, time per
contribution, the stage seconds (``seconds_split``: "fused" for the one-kernel
layout, else the stages of the staged layout), the selection funnel and the
peak RSS.  Fewer spp at large K, so that every configuration traces a few
million native samples.

    .venv/bin/python bench/bench_views.py                     # the full table
    .venv/bin/python bench/bench_views.py --views 8,200 --resolutions 64
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS_DIR, markdown_table, write_json, write_text  # noqa: E402

SCENES = Path(__file__).resolve().parents[2] / "shared" / "scenes"
#: The scenes of the suite this benchmark knows how to frame: the XML file and
#: the rig's radius.  The object is the scene's smallest shape that is not an
#: emitter (its bounding-box centre is the target): ``scene.shapes()`` comes
#: in another order in every process.
OBJECTS = {"tire": ("tire/scene.xml", 100.0)}
#: Native samples per configuration (spp = this / (K W H), at least 1).
SAMPLES = 4 << 20


def fibonacci(n: int, hemisphere: bool):
    """n unit vectors, y up: equal-area Fibonacci points on the sphere, or on
    the upper hemisphere (y > 0)."""
    golden = math.pi * (3.0 - math.sqrt(5.0))
    out = []
    for i in range(n):
        y = 1.0 - (i + 0.5) / n if hemisphere else 1.0 - 2.0 * (i + 0.5) / n
        r = math.sqrt(max(0.0, 1.0 - y * y))
        phi = i * golden
        out.append((r * math.cos(phi), y, r * math.sin(phi)))
    return out


def rig_observers(kind: str, n: int, target, radius: float, res: int, fov: float):
    """K observers on a Fibonacci ``kind`` ("sphere" or "hemisphere") around
    ``target``, each looking at it; up is +y (+z where the view is near vertical)."""
    from mvpt.observers import Observer

    obs = []
    for i, d in enumerate(fibonacci(n, kind == "hemisphere")):
        origin = tuple(t + radius * c for t, c in zip(target, d, strict=True))
        up = (0.0, 0.0, 1.0) if abs(d[1]) > 0.999 else (0.0, 1.0, 0.0)
        obs.append(
            Observer(
                name=f"v{i:03d}",
                origin=origin,
                target=tuple(target),
                up=up,
                fov=fov,
                width=res,
                height=res,
                near_clip=0.1,
            )
        )
    return obs


def object_centre(scene) -> list[float]:
    """The bounding-box centre of the scene's smallest shape that is not an emitter."""
    boxes = [s.bbox() for s in scene.shapes() if not s.is_emitter()]
    box = min(boxes, key=lambda b: float(max(b.max - b.min)))
    return [float(x) for x in box.center()]


def spp_for(views: int, res: int) -> int:
    return max(1, round(SAMPLES / (views * res * res)))


def child(cfg: dict) -> dict:
    """One configuration in this process: warm-up, timed render, figures."""
    from common import machine_info, peak_rss_mib, select_backend

    select_backend(cfg["backend"])
    import mitsuba as mi

    from mvpt import api
    from mvpt.job import Job, RenderSettings

    xml, radius = OBJECTS[cfg["scene"]]
    path = str(SCENES / xml)
    target = object_centre(mi.load_file(path))

    def job(res, spp):
        obs = rig_observers(cfg["rig"], cfg["views"], target, radius, res, cfg["fov"])
        # The independent method is the cost of a path: without the side
        # estimator of the emission seen directly (its paths add it).
        extra = {"seen_emission": 0.0} if cfg["method"] == "independent" else {}
        settings = RenderSettings(
            method=cfg["method"], spp=spp, seed=cfg["seed"], quiet=True, **extra
        )
        for key, value in cfg.get("multiview", {}).items():
            settings.multiview = type(settings.multiview)(
                **{**settings.multiview.__dict__, key: value}
            )
        return Job(scene=path, observers=obs, settings=settings)

    warm = api.render(job(32, 1), progress=False)
    rss_after_warm = peak_rss_mib()
    run = api.render(job(cfg["res"], cfg["spp"]), progress=False)
    s = run.stats
    members = cfg["views"]
    fused_max = s.get("multiview", {}).get("fused_max_members", 0)
    layout = "independent" if cfg["method"] == "independent" else (
        "fused" if members <= fused_max else "staged"
    )  # fmt: skip
    contributions = s.get("contributions", s["paths"])
    render_s = s["render_seconds"]
    # The method's own chunks (stages or fused kernels); the independent
    # method has no split: its render seconds.
    chunk_s = sum((s.get("seconds_split") or {}).values()) or render_s
    return {
        **{k: cfg[k] for k in ("scene", "rig", "views", "res", "spp", "method")},
        "layout": layout,
        "target": target,
        "seconds": s["seconds"],
        "render_seconds": render_s,
        "compile_seconds": s["compile_seconds"],
        "warm_up_seconds": warm.stats["seconds"],
        "paths": s["paths"],
        "contributions": contributions,
        "contributions_per_path": contributions / max(s["paths"], 1),
        "chunk_seconds": chunk_s,
        "ns_per_contribution": 1e9 * chunk_s / max(contributions, 1),
        "ns_per_path": 1e9 * chunk_s / max(s["paths"], 1),
        "funnel": {
            k: s.get(k)
            for k in (
                "shareable_paths",
                "candidate_shifts",
                "passed_cheap_tests",
                "visible",
                "kept_by_roulette",
            )
        },
        "seconds_split": s.get("seconds_split"),
        "side": {k: s.get(k) for k in ("seen_emission", "unshared_paths", "view_cull")},
        "peak_rss_mib": peak_rss_mib(),
        "peak_rss_after_warm_up_mib": rss_after_warm,
        "machine": machine_info(),
    }


def run_child(cfg: dict) -> dict:
    out = subprocess.run(
        [sys.executable, __file__, "--child", json.dumps(cfg)],
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def report(rows: list[dict], title: str) -> str:
    lines = [f"# {title}", ""]
    lines.append(
        "K cameras on a Fibonacci sphere / hemisphere around the tire of the `tire` scene "
        "(shared/scenes/tire; radius 100, fov 39.6, 'sphere': half the cameras under the "
        "floor), spp mode, each configuration in its own process after an untimed 32x32 "
        "warm-up.  render s: the whole render less kernel compilation (side estimators and "
        "their set-up included); chunk s: the method's own chunks (the sum of "
        "`seconds_split`: the stages, or the fused kernels), the time the figures per path "
        "and per contribution divide.  ns / contribution: chunk seconds over contributions "
        "(native and shared); ratio: against K = 8 of the same rig and resolution.  ns / "
        "shared contribution: the multi-view chunk seconds less the independent method's "
        "seconds for as many paths (its run of the same configuration, without the "
        "seen-emission estimator), over the shared contributions (contributions less "
        "paths).  Layout: fused (one kernel per chunk, K <= `fused_max_members`) or staged "
        "(`multiview.py`)."
    )
    lines.append("")
    headers = [
        "rig", "res", "K", "spp", "layout", "render s", "chunk s", "contrib./path",
        "visible/candidate", "ns/path (ind.)", "ns/path", "ns/contrib.", "ratio to K=8",
        "ns/shared contrib.", "peak RSS MiB", "split (s)",
    ]  # fmt: skip
    ind = {(r["rig"], r["res"], r["views"]): r for r in rows if r["method"] == "independent"}
    mv = [r for r in rows if r["method"] == "multiview"]
    base = {(r["rig"], r["res"]): r["ns_per_contribution"] for r in mv if r["views"] == 8}
    table = []
    for r in mv:
        f = r["funnel"]
        vis = f["visible"] / f["candidate_shifts"] if f.get("candidate_shifts") else None
        split = r["seconds_split"] or {}
        split_text = ", ".join(f"{k} {v:.1f}" for k, v in split.items() if v > 0.05)
        b = base.get((r["rig"], r["res"]))
        i = ind.get((r["rig"], r["res"], r["views"]))
        shared = r["contributions"] - r["paths"]
        per_shared = None
        if i is not None and shared > 0:
            extra = r["chunk_seconds"] - i["ns_per_path"] * 1e-9 * r["paths"]
            per_shared = 1e9 * extra / shared
        table.append(
            [
                r["rig"],
                f"{r['res']}",
                f"{r['views']}",
                f"{r['spp']}",
                r["layout"],
                f"{r['render_seconds']:.1f}",
                f"{r['chunk_seconds']:.1f}",
                f"{r['contributions_per_path']:.2f}",
                "n/a" if vis is None else f"{vis:.3f}",
                "n/a" if i is None else f"{i['ns_per_path']:.0f}",
                f"{r['ns_per_path']:.0f}",
                f"{r['ns_per_contribution']:.0f}",
                "n/a" if not b else f"{r['ns_per_contribution'] / b:.2f}",
                "n/a" if per_shared is None else f"{per_shared:.0f}",
                f"{r['peak_rss_mib']:.0f}",
                split_text,
            ]
        )
    lines.append(markdown_table(headers, table))
    m = rows[0]["machine"] if rows else None
    if m:
        lines.append(
            f"Machine: {m['cpu_count']} CPUs ({m['drjit_threads']} Dr.Jit threads), "
            f"{m['platform']}, Mitsuba {m['mitsuba']}, Dr.Jit {m['drjit']}; shared with "
            "other work, so ratios within one run mean more than absolute seconds."
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--backend", default="llvm", choices=["llvm", "cuda"])
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--report-only", action="store_true", help="rewrite the .md from the .json")
    ap.add_argument("--scene", default="tire", choices=sorted(OBJECTS))
    ap.add_argument("--rigs", default="sphere,hemisphere")
    ap.add_argument("--views", default="8,32,100,200")
    ap.add_argument("--resolutions", default="64,256")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fov", type=float, default=39.6)
    ap.add_argument(
        "--no-independent",
        dest="independent",
        action="store_false",
        help="skip the independent method's runs (the cost of a path without sharing)",
    )
    ap.add_argument("--name", default=None, help="results file stem (default views-BACKEND)")
    ap.add_argument(
        "--multiview", default="{}", help="JSON of MultiviewSettings overrides, e.g. a study switch"
    )
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(json.loads(args.child))))
        return
    name = args.name or f"views-{args.backend}"
    title = f"Views: sphere and hemisphere rigs, K = {args.views} ({args.backend})"
    if args.report_only:
        rows = json.loads((RESULTS_DIR / f"{name}.json").read_text())["rows"]
        write_text(RESULTS_DIR / f"{name}.md", report(rows, title))
        return
    rows = []
    methods = (["independent"] if args.independent else []) + ["multiview"]
    for res in (int(x) for x in args.resolutions.split(",")):
        for rig in args.rigs.split(","):
            for views in (int(x) for x in args.views.split(",")):
                for method in methods:
                    cfg = {
                        "backend": args.backend, "scene": args.scene, "rig": rig,
                        "views": views, "res": res, "spp": spp_for(views, res),
                        "method": method, "seed": args.seed, "fov": args.fov,
                        "multiview": json.loads(args.multiview),
                    }  # fmt: skip
                    row = run_child(cfg)
                    rows.append(row)
                    write_json(
                        RESULTS_DIR / f"{name}.json", {"samples_per_config": SAMPLES, "rows": rows}
                    )
                    print(
                        f"{rig} {res} K={views} {method}: {row['render_seconds']:.1f} s, "
                        f"{row['contributions_per_path']:.2f} contrib/path, "
                        f"{row['ns_per_contribution']:.0f} ns/contrib, "
                        f"{row['peak_rss_mib']:.0f} MiB, {row['seconds_split']}",
                        flush=True,
                    )
    write_json(RESULTS_DIR / f"{name}.json", {"samples_per_config": SAMPLES, "rows": rows})
    text = report(rows, title)
    write_text(RESULTS_DIR / f"{name}.md", text)
    print(text)


if __name__ == "__main__":
    main()
