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
import statistics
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


def rig_observers(kind: str, n: int, target, radius: float, res: int, fov: float):
    """K observers of mvpt's ``kind`` rig ("sphere" or "hemisphere") around
    ``target``, each looking at it, y up."""
    from mvpt.observers import Observer, rig_hemisphere, rig_sphere

    t = tuple(float(c) for c in target)
    base = Observer(
        name="v", origin=(t[0], t[1], t[2] + radius), target=t, fov=fov, width=res, height=res,
        near_clip=0.1,
    )  # fmt: skip
    return (rig_hemisphere if kind == "hemisphere" else rig_sphere)(base, n, radius, t)


def object_centre(scene) -> list[float]:
    """The bounding-box centre of the scene's smallest shape that is not an emitter."""
    boxes = [s.bbox() for s in scene.shapes() if not s.is_emitter()]
    box = min(boxes, key=lambda b: float(max(b.max - b.min)))
    return [float(x) for x in box.center()]


def spp_for(views: int, res: int, samples: int = SAMPLES) -> int:
    return max(1, round(samples / (views * res * res)))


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
        "paths).  In ind. paths: ns / contribution over the independent method's ns / path "
        "of the same configuration, rendered just before it (the machine's speed drifts by "
        "2x over minutes; this ratio cancels most of it), and its ratio to K = 8.  Layout: "
        "fused (one kernel per chunk, K <= `fused_max_members`) or staged (`multiview.py`)."
    )
    lines.append("")
    headers = [
        "rig", "res", "K", "round", "spp", "layout", "render s", "chunk s", "contrib./path",
        "visible/candidate", "ns/path (ind.)", "ns/path", "ns/contrib.", "ratio to K=8",
        "in ind. paths", "ratio to K=8", "ns/shared contrib.", "peak RSS MiB", "split (s)",
    ]  # fmt: skip

    def key(r, views=None):
        return (r["rig"], r["res"], r.get("round", 0), r["views"] if views is None else views)

    ind = {key(r): r for r in rows if r["method"] == "independent"}
    mv = [r for r in rows if r["method"] == "multiview"]
    by_key = {key(r): r for r in mv}

    def in_paths(r):
        i = ind.get(key(r))
        return r["ns_per_contribution"] / i["ns_per_path"] if i else None

    def ratios(r):
        """(ns / contribution, in independent paths), each over K = 8's of the same round."""
        b = by_key.get(key(r, 8))
        if b is None:
            return None, None
        a, c = in_paths(r), in_paths(b)
        return r["ns_per_contribution"] / b["ns_per_contribution"], (a / c if a and c else None)

    table = []
    for r in mv:
        f = r["funnel"]
        vis = f["visible"] / f["candidate_shifts"] if f.get("candidate_shifts") else None
        split = r["seconds_split"] or {}
        split_text = ", ".join(f"{k} {v:.1f}" for k, v in split.items() if v > 0.05)
        i = ind.get(key(r))
        shared = r["contributions"] - r["paths"]
        per_shared = None
        if i is not None and shared > 0:
            extra = r["chunk_seconds"] - i["ns_per_path"] * 1e-9 * r["paths"]
            per_shared = 1e9 * extra / shared
        ratio, ratio_paths = ratios(r)
        table.append(
            [
                r["rig"],
                f"{r['res']}",
                f"{r['views']}",
                f"{r.get('round', 0)}",
                f"{r['spp']}",
                r["layout"],
                f"{r['render_seconds']:.1f}",
                f"{r['chunk_seconds']:.1f}",
                f"{r['contributions_per_path']:.2f}",
                "n/a" if vis is None else f"{vis:.3f}",
                "n/a" if i is None else f"{i['ns_per_path']:.0f}",
                f"{r['ns_per_path']:.0f}",
                f"{r['ns_per_contribution']:.0f}",
                "n/a" if ratio is None else f"{ratio:.2f}",
                "n/a" if in_paths(r) is None else f"{in_paths(r):.3f}",
                "n/a" if ratio_paths is None else f"{ratio_paths:.2f}",
                "n/a" if per_shared is None else f"{per_shared:.0f}",
                f"{r['peak_rss_mib']:.0f}",
                split_text,
            ]
        )
    rounds = max((r.get("round", 0) for r in rows), default=0) + 1
    if rounds > 1:
        lines.append(f"Medians over the {rounds} rounds (each round renders every K in turn):")
        lines.append("")
        groups: dict = {}
        for r in mv:
            groups.setdefault((r["rig"], r["res"], r["views"]), []).append(ratios(r))
        summary = []
        for (rig, res, views), rs in groups.items():
            a = [x for x, _ in rs if x is not None]
            b = [y for _, y in rs if y is not None]
            med = [f"{statistics.median(v):.2f} [{min(v):.2f}-{max(v):.2f}]" if v else "n/a"
                   for v in (a, b)]  # fmt: skip
            summary.append([rig, str(res), str(views), *med])
        lines.append(
            markdown_table(
                ["rig", "res", "K", "ns/contrib. over K=8 [range]", "in ind. paths over K=8"],
                summary,
            )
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
        "--rounds",
        type=int,
        default=1,
        help="render the configurations this many times in turn (ratios per round)",
    )
    ap.add_argument("--samples", type=int, default=SAMPLES, help="native samples per configuration")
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
    data = {"samples_per_config": args.samples, "rounds": args.rounds, "rows": rows}
    for res in (int(x) for x in args.resolutions.split(",")):
        for rig in args.rigs.split(","):
            for round_ in range(args.rounds):
                for views in (int(x) for x in args.views.split(",")):
                    for method in methods:
                        cfg = {
                            "backend": args.backend, "scene": args.scene, "rig": rig,
                            "views": views, "res": res, "method": method,
                            "spp": spp_for(views, res, args.samples),
                            "seed": args.seed, "fov": args.fov,
                            "multiview": json.loads(args.multiview),
                        }  # fmt: skip
                        row = {**run_child(cfg), "round": round_}
                        rows.append(row)
                        write_json(RESULTS_DIR / f"{name}.json", data)
                        print(
                            f"{rig} {res} K={views} {method} round {round_}: "
                            f"{row['render_seconds']:.1f} s, "
                            f"{row['contributions_per_path']:.2f} contrib/path, "
                            f"{row['ns_per_contribution']:.0f} ns/contrib, "
                            f"{row['peak_rss_mib']:.0f} MiB, {row['seconds_split']}",
                            flush=True,
                        )
    write_json(RESULTS_DIR / f"{name}.json", data)
    text = report(rows, title)
    write_text(RESULTS_DIR / f"{name}.md", text)
    print(text)


if __name__ == "__main__":
    main()
