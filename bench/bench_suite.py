"""The equal-time comparison over the public scene suite and the built-ins.

Every scene of ``../shared/scenes/`` (each folder's ``scene.xml``) and every
built-in scene, each rig, each film size: ``mvpt compare`` (Mitsuba ``path``
with its better sampler, our independent, multi-view and adaptive multi-view
methods at equal time against a long reference) run on it, one scene at a time.
Rig spacings are a fixed fraction of the distance from the base camera to
what its centre ray hits, so that they scale with the scene.

    .venv/bin/python bench/bench_suite.py --seconds 30            # everything
    .venv/bin/python bench/bench_suite.py --scenes tire --rigs grid --sizes 64 --seconds 2

Writes ``suite-llvm.json`` and ``suite-llvm.md`` (one row per scene, rig and
size) into ``--out-dir``; each comparison runs in a process of its own (``--in-process``:
all in this one) and writes its report to ``bench/cache/suite/``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from common import machine_info, machine_line, markdown_table, select_backend

from mvpt.compare.metrics import CLASSES, optional_text, share_text
from mvpt.observers import PIXEL_FILTERS

ROOT = Path(__file__).resolve().parent.parent
SUITE = ROOT.parent / "shared" / "scenes"
RESULTS_DIR = ROOT / "bench" / "results"
CACHE_DIR = ROOT / "bench" / "cache" / "suite"
BUILTINS = ("cornell-box", "cornell-glossy")
#: Rig spacing (grid) and interocular distance (stereo) as fractions of the
#: base camera's distance to its centre hit (cornell-box: 4.9 units).
GRID_FRACTION = 0.01
STEREO_FRACTION = 0.013
RIGS = {
    "stereo": lambda d: f"stereo:{STEREO_FRACTION * d:.4g}",
    "grid": lambda d: f"grid:4x4:{GRID_FRACTION * d:.4g}",
    "orbit": lambda d: "orbit:8:30",
    "sphere": lambda d: "sphere:32",
    # The capture workloads (issue 22): a NeRF/3DGS hemisphere, a Looking Glass quilt.
    "hemisphere": lambda d: "hemisphere:100",
    "quilt": lambda d: "quilt:45",
}
METHODS = ("independent", "multiview", "multiview-adaptive")


def suite_scenes(names: list[str] | None) -> dict[str, str]:
    """Scene name -> what ``--scene`` takes, the suite's folders then the built-ins."""
    found = {p.parent.name: str(p) for p in sorted(SUITE.glob("*/scene.xml"))}
    found.update({b: b for b in BUILTINS})
    if names:
        missing = [n for n in names if n not in found]
        if missing:
            raise SystemExit(f"unknown scene(s) {missing}; known: {', '.join(found)}")
        found = {n: found[n] for n in names}
    return found


def centre_distance(spec: str) -> float:
    """Distance from the base camera to the first hit of its centre ray."""
    import drjit as dr
    import mitsuba as mi

    from mvpt.scene.loader import load_scene

    loaded = load_scene(spec, {})
    cam = loaded.cameras[0]
    origin, target = mi.Point3f(cam.origin), mi.Point3f(cam.target)
    ray = mi.Ray3f(origin, dr.normalize(target - origin))
    si = loaded.scene.ray_intersect(ray)
    if si.is_valid()[0]:
        return float(si.t[0])
    return float(dr.norm(loaded.scene.bbox().extents())[0]) / 2


SIDE_ESTIMATORS = ("seen_emission", "unshared_paths")


def side_seconds(stats: dict) -> float:
    """Seconds of a run's side estimators (the emission seen directly, the unshared
    pixels' extra paths), which its total seconds include and its paths do not."""
    return sum((stats.get(k) or {}).get("seconds", 0.0) for k in SIDE_ESTIMATORS)


def kernel_cost_per_path(m: dict, name: str) -> float | None:
    """Seconds per path of the multi-view path kernels (``seconds_split`` summed) over
    the independent method's seconds per path, its side estimators' seconds taken off
    (its paths then pay for its film and pass overhead, which ``seconds_split`` holds
    only in part: its ``splat`` stage)."""
    s, i = m[name]["stats"], m["independent"]["stats"]
    split = s.get("seconds_split")
    if not split or not s.get("paths") or not i.get("paths"):
        return None
    ind = (m["independent"]["seconds"] - side_seconds(i)) / i["paths"]
    return (sum(split.values()) / s["paths"]) / ind if ind > 0 else None


def mv_over_independent(m: dict) -> dict:
    """Multi-view over independent, MSE x seconds (and relative MSE): of the mean
    errors, and the range of the repeats' own ratios (one ratio without repeats)."""
    mv, ind = m["multiview"], m["independent"]
    reps = list(zip(ind.get("repeat_speedups", []), mv.get("repeat_speedups", []), strict=True))
    out = {}
    for key in ("speedup", "speedup_relmse"):
        ratios = [b[key] / a[key] for a, b in reps] or [mv[key] / ind[key]]
        out[key] = mv[key] / ind[key]
        out[key + "_range"] = [min(ratios), max(ratios)]
    out["repeats"] = max(len(reps), 1)
    if "seeds" in mv and "seeds" in ind:  # the same from the repeats' spread, no reference
        for key in ("speedup", "speedup_relmse"):
            out[key + "_seeds"] = mv["seeds"][key] / ind["seeds"][key]
    return out


def denoised_ratios(m: dict) -> dict | None:
    """Multi-view over Mitsuba path and over independent, before and after denoising:
    equal-time MSE ratios (linear, relative) and HDR-FLIP ratios (None: not measured)."""
    mv = m["multiview"]
    if "denoised" not in mv:
        return None

    def ratios(base: dict) -> dict:
        bd, md = base["denoised"], mv["denoised"]
        return {
            "mse": base["mse"] / mv["mse"],
            "relmse": base["relmse"] / mv["relmse"],
            "mse_denoised": bd["mse"] / md["mse"],
            "relmse_denoised": bd["relmse"] / md["relmse"],
            "flip": base["flip"] / mv["flip"] if mv.get("flip") else None,
            "flip_denoised": bd["flip"] / md["flip"] if md.get("flip") else None,
        }

    return {
        "over_path": ratios(m["path"]),
        "over_independent": ratios(m["independent"]),
        "flip": {k: m[k].get("flip") for k in ("path", "independent", "multiview")},
        "flip_denoised": {
            k: m[k]["denoised"].get("flip") for k in ("path", "independent", "multiview")
        },
    }


def row(summary: dict, scene: str, rig: str, size: int) -> dict:
    """What the suite's table keeps of one comparison."""
    m = summary["methods"]
    ind = m["independent"]

    def cost_per_path(name: str, unshared_counted: bool = False) -> float | None:
        # Seconds per path against the independent method's (same budget); with
        # ``unshared_counted``, the unshared pixels' extra paths are paths too.
        s, i = m[name]["stats"], ind["stats"]
        paths = s.get("paths", 0)
        if unshared_counted:
            paths += (s.get("unshared_paths") or {}).get("paths", 0)
        if not paths or not i.get("paths"):
            return None
        return (m[name]["seconds"] / paths) / (ind["seconds"] / i["paths"])

    out = {"scene": scene, "rig": rig, "size": size, "seconds": summary["time"]}
    out["mv_over_independent"] = mv_over_independent(m)
    out["mitsuba_sampler"] = summary["mitsuba_sampler"]
    out["reference_noise_limited"] = any(v.get("reference_noise_limited") for v in m.values())
    out["pixel_share"] = summary.get("pixel_share")
    out["path"] = {"error_share": m["path"].get("error_share")}
    out["denoised"] = denoised_ratios(m)
    for name in METHODS:
        if name not in m:
            continue
        out[name] = {
            "speedup_mse": m[name]["speedup"],
            "speedup_relmse": m[name]["speedup_relmse"],
            "speedup_block": m[name].get("speedup_block"),
            "spp": m[name]["spp_mean"],
            "contributions_per_path": m[name]["stats"].get("contributions_per_path"),
            "cost_per_path": cost_per_path(name),
            "cost_per_traced_path": cost_per_path(name, unshared_counted=True),
            "kernel_cost_per_path": kernel_cost_per_path(m, name),
            "error_share": m[name].get("error_share"),
        }
    return out


COLUMNS = (
    "scene", "rig", "size", "S [s]", "ref. noise-limited", "independent MSE / relMSE",
    "multi-view MSE / relMSE",
    "mv over ind MSE [range] / relMSE [range]", "mv over ind, no reference, MSE / relMSE",
    "adaptive MSE / relMSE", "block MSE ind / mv / ad", "spp ind / mv", "contrib./path",
    "mv cost/path", "mv cost/traced path", "mv kernel cost/path", "pixels emit/edge/sharp %",
    "path error emit/edge/sharp %", "mv error emit/edge/sharp %",
)  # fmt: skip


def _shares(share: dict | None) -> str:
    """Shares of the emitter, edge and sharp pixel classes, in per cent."""
    return share_text(share, CLASSES[:3], unit="")


def _over(v: dict | None) -> str:
    """Multi-view over independent with the range over the repeats."""
    if not v:
        return "n/a"
    return " / ".join(
        f"{v[k]:.2f} [{v[k + '_range'][0]:.2f}-{v[k + '_range'][1]:.2f}]"
        for k in ("speedup", "speedup_relmse")
    )


def _over_seeds(v: dict | None) -> str:
    """Multi-view over independent from the spread of each method's repeats."""
    if not v or "speedup_seeds" not in v:
        return "n/a"
    return f"{v['speedup_seeds']:.2f} / {v['speedup_relmse_seeds']:.2f}"


def _cells(r: dict) -> list[str]:
    def pair(k: str) -> str:
        v = r.get(k)
        return f"{v['speedup_mse']:.2f} / {v['speedup_relmse']:.2f}" if v else "n/a"

    mv, ind = r["multiview"], r["independent"]
    blocks = [optional_text((r.get(k) or {}).get("speedup_block")) for k in METHODS]
    return [
        r["scene"], r["rig"], str(r["size"]), f"{r['seconds']:g}",
        {True: "yes", False: "no"}.get(r.get("reference_noise_limited"), "n/a"),
        pair("independent"), pair("multiview"), _over(r.get("mv_over_independent")),
        _over_seeds(r.get("mv_over_independent")),
        pair("multiview-adaptive"), " / ".join(blocks),
        f"{ind['spp']:.0f} / {mv['spp']:.0f}", f"{mv['contributions_per_path'] or 0:.2f}",
        optional_text(mv["cost_per_path"]), optional_text(mv.get("cost_per_traced_path")),
        optional_text(mv.get("kernel_cost_per_path")),
        _shares(r.get("pixel_share")), _shares((r.get("path") or {}).get("error_share")),
        _shares(mv.get("error_share")),
    ]  # fmt: skip


def markdown(rows: list[dict], info: dict) -> str:
    lines = [
        "### Equal time over the scene suite: speed-up over Mitsuba `path`",
        "",
        "Speed-up = Mitsuba's MSE x seconds / ours (its better sampler; > 1: ours faster to "
        "equal quality), in linear MSE, relative MSE and the MSE of 8 x 8 block means "
        "(low-frequency error); cost per path against our independent method's: all seconds "
        "(mv cost/path), all seconds over every path traced, the unshared pixels' extra "
        "independent paths counted (mv cost/traced path), or the multi-view path kernels' "
        "alone (`seconds_split`) against the "
        "independent seconds less its side estimators' (mv kernel cost/path). Error shares: "
        "of a method's squared error (not corrected for the reference's noise), the part in "
        "pixels that see a light / a geometric edge / a surface the multi-view method does not "
        "share or a sharp gloss (the classes overlap); pixels: their fractions of the pixels. "
        "Errors and seconds are the means of R renders of each method, in turn (R in the "
        "JSON); mv over ind: the multi-view method's speed-up over the independent one, with "
        "the range of the R renders' own ratios; no reference: the same ratio from each "
        "method's MSE estimated by the variance between its R renders (blind to a bias, free "
        "of the reference's noise, which a scene of rare, very bright paths puts in every "
        "reference). Ref. noise-limited: the reference's own noise "
        "(from its halves) is most of some view's squared error, so that view's MSE is only "
        "bounded (metrics.NOISE_FLOOR): read its speed-ups as noise.",
        "",
        markdown_table(list(COLUMNS), [_cells(r) for r in rows]).rstrip("\n"),
    ]
    lines += _denoised_table(rows)
    lines.append(machine_line(info))
    return "\n".join(lines)


DENOISED_COLUMNS = (
    "scene", "rig", "size", "mv over path MSE noisy / denoised",
    "mv over path relMSE noisy / denoised", "mv over path FLIP noisy / denoised",
    "mv over ind MSE noisy / denoised", "mv over ind relMSE noisy / denoised",
    "mv over ind FLIP noisy / denoised", "FLIP path / ind / mv noisy",
    "FLIP path / ind / mv denoised",
)  # fmt: skip


def _denoised_table(rows: list[dict]) -> list[str]:
    """The rows after denoising (Open Image Denoise on every method's views; the
    reference not denoised): equal-time ratios, > 1 where the multi-view method is
    closer to the reference."""
    with_dn = [r for r in rows if r.get("denoised")]
    if not with_dn:
        return []

    def pair(d: dict, k: str) -> str:
        return f"{optional_text(d[k])} / {optional_text(d[k + '_denoised'])}"

    def flips(d: dict) -> str:
        return " / ".join(optional_text(d[k], ".4f") for k in ("path", "independent", "multiview"))

    lines = [
        "",
        "### After denoising (Open Image Denoise, albedo + normal; the reference not denoised)",
        "",
        "Equal-time ratios of the errors, the other method's over the multi-view method's "
        "(> 1: multi-view closer to the reference), of the noisy views and of the same views "
        "denoised; FLIP: mean HDR-FLIP error (0 = identical). A denoised error does not fall as "
        "1 / time, so these are ratios at equal time, not times to equal quality.",
        "",
    ]
    table = []
    for r in with_dn:
        d = r["denoised"]
        p, i = d["over_path"], d["over_independent"]
        cells = [r["scene"], r["rig"], str(r["size"])]
        cells += [pair(p, "mse"), pair(p, "relmse"), pair(p, "flip")]
        cells += [pair(i, "mse"), pair(i, "relmse"), pair(i, "flip")]
        cells += [flips(d["flip"]), flips(d["flip_denoised"])]
        table.append(cells)
    return lines + [markdown_table(list(DENOISED_COLUMNS), table).rstrip("\n")]


def _passed_on(args) -> list[str]:
    """The options a comparison's own process takes from this one."""
    out = ["--seconds", str(args.seconds), "--repeats", str(args.repeats)]
    out += ["--backend", args.backend, "--scenes", *suite_scenes(args.scenes)]
    out += ["--rigs", *args.rigs, "--sizes", *map(str, args.sizes)]
    out += ["--reference-factor", str(args.reference_factor)]
    out += ["--no-adaptive"] if args.no_adaptive else []
    out += ["--pixel-filter", args.pixel_filter] if args.pixel_filter else []
    return out + (["--threads", str(args.threads)] if args.threads else [])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenes", nargs="*", help="scene names (default: all)")
    p.add_argument("--rigs", nargs="*", choices=list(RIGS), default=list(RIGS))
    p.add_argument("--sizes", nargs="*", type=int, default=[64, 256])
    p.add_argument("--seconds", type=float, default=30.0, help="equal time per method")
    p.add_argument(
        "--repeats", type=int, default=3, help="renders of each method at S (errors: their means)"
    )
    p.add_argument("--backend", default="llvm", choices=("llvm", "cuda"))
    p.add_argument("--threads", type=int, help="Dr.Jit CPU threads (default: all cores)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="take the comparisons already in bench/cache/suite (same rig and size) as they are",
    )
    p.add_argument("--out-dir", type=Path, default=RESULTS_DIR)
    p.add_argument("--stem", default="suite", help="results file name: STEM-BACKEND.{json,md}")
    p.add_argument(
        "--reference-factor", type=float, default=8.0, help="reference time = F x --seconds"
    )
    p.add_argument(
        "--in-process",
        action="store_true",
        help="run every comparison in this process (default: each in a process of its own; "
        "a scene left alive makes every later kernel larger: docs/tuning.md)",
    )
    p.add_argument(
        "--no-adaptive",
        action="store_true",
        help="leave the adaptive method out (each method renders with the scene's own pixel "
        "filter either way; before 2026-12-24 comparing the adaptive method gave every "
        "method the box)",
    )
    p.add_argument(
        "--pixel-filter",
        choices=PIXEL_FILTERS,
        help="every view's pixel filter (default: each scene's own; README's first table: box)",
    )
    p.add_argument("--one", nargs=3, metavar=("SCENE", "RIG", "SIZE"), help=argparse.SUPPRESS)
    args = p.parse_args()
    variant = select_backend(args.backend)
    if args.threads:
        import drjit as dr

        dr.set_thread_count(args.threads)

    from mvpt.compare import CompareOptions, compare
    from mvpt.job import Job, RenderSettings

    rows = []
    for name, spec in suite_scenes(args.scenes).items():
        if args.one and name != args.one[0]:
            continue
        distance = centre_distance(spec)
        for rig_name in args.rigs:
            rig = RIGS[rig_name](distance)
            for size in args.sizes:
                settings = RenderSettings(backend=args.backend, quiet=True)
                job = Job(
                    scene=spec, rig=rig, resolution=(size, size), settings=settings,
                    pixel_filter=args.pixel_filter,
                )  # fmt: skip
                out = CACHE_DIR / f"{name}-{rig_name}-{size}"
                options = CompareOptions(
                    seconds=args.seconds,
                    out=str(out),
                    curves=False,
                    adaptive=not args.no_adaptive,
                    repeats=args.repeats,
                    reference_factor=args.reference_factor,
                )
                cached = out / "summary.json"
                if args.one and args.one != [name, rig_name, str(size)]:
                    continue
                if args.resume and cached.exists():
                    summary = json.loads(cached.read_text())
                elif args.in_process or args.one:
                    summary = compare(job, options, log=lambda m: None)
                    if args.one:
                        return
                else:
                    cached.unlink(missing_ok=True)
                    one = [sys.executable, __file__, "--one", name, rig_name, str(size)]
                    subprocess.run([*one, *_passed_on(args)], check=True)
                    summary = json.loads(cached.read_text())
                rows.append(row(summary, name, rig, size))
                r = rows[-1]
                print(
                    f"{name} {rig} {size}: multi-view {r['multiview']['speedup_mse']:.2f}x "
                    f"(relMSE {r['multiview']['speedup_relmse']:.2f}x) over Mitsuba path",
                    flush=True,
                )
    info = machine_info(variant)
    stem = f"{args.stem}-{args.backend}"
    args.out_dir.mkdir(parents=True, exist_ok=True)
    data = {"machine": info, "seconds": args.seconds, "repeats": args.repeats, "rows": rows}
    (args.out_dir / f"{stem}.json").write_text(json.dumps(data, indent=2) + "\n")
    (args.out_dir / f"{stem}.md").write_text(markdown(rows, info))


if __name__ == "__main__":
    main()
