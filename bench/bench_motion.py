"""Motion: the independent method against the multi-view method on an animation.

cornell-moving-cubes (two cubes moving over t in [0, 1]) seen through the rig
``frames:8:24:SHUTTER``: 8 frames of the scene camera, frame i open over
[i/24, (i + SHUTTER)/24].  For SHUTTER > 1 the exposures of neighbouring
frames overlap and the multi-view method can share a path with every frame
whose shutter is open at the path's time; for SHUTTER <= 1 it shares nothing
(each time is seen by one frame only), so it should be no better than the
independent method there.

For each shutter fraction (``--shutters``, default 0.5 1 2 4) both methods
render the same observers for the same wall time (``RenderSettings(time=S)``,
``--seconds``, default 12 s) with the ``independent`` sampler (motion passes
use it anyway for all but the film points, which are stratified over each
pass's time steps), through the equal-time driver
(:mod:`mvpt.compare.equal_time`): one untimed warm-up pass each (it includes
JIT compilation), then the timed renders of a repetition in turn, one pass of
each at a time, each counting only its own time, so that all see the same
machine load; which one starts flips per fraction and repetition.  Every
render gets the scene's animation.  At the fractions of
``--shifted-at`` (default 2) a third render, ``multiview-shifted``, turns off
the merging of coincident frames (``merge_coincident = false``: every frame
is traced and its paths shifted to the others like any observer's), to show
what the merging gives.

Reference per fraction: a long independent render in TWO halves with
different seeds, ``RenderSettings(spp=N)`` each half N/2, N the smallest
multiple of 8 >= ``--reference-factor`` (6) x the spp the timed independent
render reached (or ``--reference-spp``); cached in ``bench/cache/`` as
``.npz`` keyed by a hash of the config.  The MSE is corrected by the
reference's noise as in ``bench_equal_time.py``:
``mean((x - ref)^2) - mean((h1 - h2)^2) / 4``; the relative MSE likewise
(approximately).

``--scene FILE.glb`` runs the same comparison on a glTF shot (its own camera
and animation, mvpt.scene.gltf) through the rig ``frames:F::SHUTTER``, F
frames spanning the animation's time range (``--frames``, default 8; ``--fps``
to fix the rate instead); ``bench/gltf_shot.py`` writes the scripted shot the
results ``gltf-motion-<backend>`` come from (``--stem``).

Reported per fraction: the spp each method reached, the corrected MSE and
relMSE ratios independent / multi-view (the time-to-equal-quality speed-up;
target >= 1.5 at SHUTTER = 2), the multi-view contributions per path,
``shared_outside_shutter`` (must be 0: no path is shared with a frame whose
shutter is closed at its time) and the share of each render's wall time spent
setting the geometry to the time steps.  Results:
``bench/results/motion-<backend>.json`` and ``.md``.

    .venv/bin/python bench/bench_motion.py
    .venv/bin/python bench/bench_motion.py --seconds 6 --resolution 48 --shutters 2
    .venv/bin/python bench/gltf_shot.py bench/cache/shot.glb
    .venv/bin/python bench/bench_motion.py --scene bench/cache/shot.glb --stem gltf-motion \
        --shutters 2 --resolution 48 --seconds 15 --repeats 2
"""

from __future__ import annotations

import argparse
import faulthandler
import hashlib
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from common import (
    RESULTS_DIR,
    fmt,
    image_metrics,
    load_builtin,
    load_reference,
    machine_info,
    machine_line,
    markdown_table,
    peak_rss_mib,
    ratio,
    render_reference,
    run_entry,
    sci,
    select_backend,
    write_json,
    write_text,
)

from mvpt.compare import equal_time

SCENE = "cornell-moving-cubes"
FRAMES, FPS = 8, 24
SAMPLER = "independent"
DEFAULT_SHUTTERS = (0.5, 1.0, 2.0, 4.0)
TARGET_SHUTTER, TARGET_RATIO = 2.0, 1.5
METHODS = ("independent", "multiview")
#: Method name -> (RenderSettings.method, multiview options).
VARIANTS = {
    "independent": ("independent", {}),
    "multiview": ("multiview", {}),
    "multiview-shifted": ("multiview", {"merge_coincident": False}),
}
WARMUP_SEED = 10_000
REFERENCE_SEEDS = (2_000_001, 2_000_002)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description="Equal-time comparison of the two methods on an animation (motion blur).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--backend", default="llvm", choices=("llvm", "cuda"))
    p.add_argument("--scene", default=SCENE, help="a built-in scene or a glTF file (.glb, .gltf)")
    p.add_argument("--frames", type=int, default=FRAMES)
    p.add_argument(
        "--fps", type=float, default=None,
        help=f"frame rate (default: {FPS:g} for built-ins, the animation's span for glTF files)",
    )  # fmt: skip
    p.add_argument("--stem", default="motion", help="results file name: STEM-BACKEND.{json,md}")
    p.add_argument("--shutters", nargs="+", type=float, default=list(DEFAULT_SHUTTERS))
    p.add_argument("--resolution", type=int, default=128, help="width = height of each frame")
    p.add_argument("--seconds", type=float, default=12.0, help="time budget per method")
    p.add_argument(
        "--repeats", type=int, default=1, help="timed renders per method (metrics averaged)"
    )
    p.add_argument(
        "--shifted-at", nargs="*", type=float, default=[TARGET_SHUTTER],
        help="shutter fractions that also render multiview-shifted (frames not merged)",
    )  # fmt: skip
    p.add_argument("--max-depth", type=int, default=8)
    p.add_argument("--reference-factor", type=float, default=6.0)
    p.add_argument("--reference-spp", type=int, default=None, help="total of both halves")
    p.add_argument("--no-cache", action="store_true")
    p.add_argument("--out-dir", type=Path, default=RESULTS_DIR)
    p.add_argument("--no-write", action="store_true")
    args = p.parse_args(argv)
    if args.seconds <= 0:
        p.error("--seconds must be > 0")
    if any(not s > 0 for s in args.shutters):
        p.error("shutter fractions must be > 0")
    return args


@dataclass
class Shot:
    """A scene, its frames and its animation, as the comparison renders them."""

    scene: object  # mi.Scene
    observers: list
    animation: object  # mvpt.scene.animation.Animation
    rig: str


def frame_rate(args) -> float | None:
    """The rig's FPS: given, else FPS for built-ins, else None (the frames span the file's
    animation)."""
    return args.fps if args.fps is not None else (None if _is_file(args.scene) else FPS)


def rig_spec(args, shutter: float) -> str:
    fps = frame_rate(args)
    return f"frames:{args.frames}:{'' if fps is None else f'{fps:g}'}:{shutter:g}"


def _is_file(scene: str) -> bool:
    return Path(scene).suffix.lower() in (".glb", ".gltf", ".xml")


def load(args, shutter: float) -> Shot:
    """The built-in's or the file's scene seen through ``frames:F:FPS:SHUTTER``."""
    rig = rig_spec(args, shutter)
    if not _is_file(args.scene):
        builtin, scene, observers = load_builtin(args.scene, rig, args.resolution)
        return Shot(scene, observers, builtin.animation(), rig)
    from mvpt.api import resolve_observers
    from mvpt.job import Job
    from mvpt.scene.loader import load_scene

    loaded = load_scene(args.scene)
    job = Job(scene=args.scene, rig=rig, resolution=(args.resolution, args.resolution))
    observers = resolve_observers(
        job, loaded.cameras, loaded.animation, time_range=loaded.time_range
    )
    return Shot(loaded.scene, observers, loaded.animation, rig)


def _scene_key(scene: str) -> str:
    """A built-in's name, or a file's name and content hash (for the reference cache)."""
    if not _is_file(scene):
        return scene
    digest = hashlib.sha256(Path(scene).read_bytes()).hexdigest()[:16]
    return f"{Path(scene).name}:{digest}"


def _settings(**settings):
    from mvpt.job import RenderSettings

    settings = {"method": "independent", "sampler": SAMPLER, "quiet": True, **settings}
    return RenderSettings(**settings).validate()


def render(shot: Shot, **settings) -> dict:
    """One render on its own (the reference halves), as ``common.run_entry`` keeps it."""
    run = equal_time.render_one(shot.scene, shot.observers, _settings(**settings), shot.animation)
    return run_entry(run, shot.observers, spp="mean")


def reference_key(args, shot: Shot, spp: int) -> dict:
    import mvpt

    return {
        "benchmark": "motion",
        "scene": _scene_key(args.scene),
        "rig": shot.rig,
        "resolution": args.resolution,
        "spp": spp,
        "max_depth": args.max_depth,
        "sampler": SAMPLER,
        "seeds": list(REFERENCE_SEEDS),
        "mvpt": mvpt.__version__,
    }


def get_reference(shot: Shot, key: dict, no_cache: bool, log) -> dict:
    ref = None if no_cache else load_reference(key, "motion")
    if ref is not None:
        log(f"  reference: cached ({Path(ref['path']).name})")
        return ref

    def render_half(seed):
        return render(
            shot, method="independent", spp=key["spp"] // 2, max_depth=key["max_depth"],
            seed=seed,
        )  # fmt: skip

    return render_reference(key, "motion", render_half, REFERENCE_SEEDS, log, no_cache)


def timed_runs(index: int, names: list[str], shot: Shot, args, log):
    """(warm-up seconds, timed runs) per method: the warm-up, then the repetitions,
    the methods of each in turn (the order flips)."""

    def settings(name: str, **kw):
        method, options = VARIANTS[name]
        return _settings(method=method, multiview=options, max_depth=args.max_depth, **kw)

    jobs = [settings(name, seed=WARMUP_SEED) for name in names]
    scene, observers = shot.scene, shot.observers
    warmup = equal_time.warm_up(scene, observers, jobs, shot.animation)
    warmup = dict(zip(names, warmup, strict=True))
    log("  warm-up " + ", ".join(f"{n} {s:.2f} s" for n, s in warmup.items()))
    reps: dict[str, list[dict]] = {m: [] for m in names}
    for rep in range(args.repeats):
        order = names if (index + rep) % 2 == 0 else names[::-1]
        jobs = [settings(name, time=args.seconds, seed=index + 1000 * rep) for name in order]
        done = equal_time.in_turn(scene, observers, jobs, shot.animation, names=order)
        for name, run in zip(order, done, strict=True):
            reps[name].append(r := run_entry(run, observers, spp="mean"))
            log(f"  rep {rep} {name:17s} {r['seconds']:6.2f} s, {r['spp']:.1f} spp")
    return warmup, reps


def method_figures(reps: list[dict], warmup_s: float, ref: dict) -> dict:
    """One method's metrics (averaged over repetitions) and the first one's statistics."""
    r = reps[0]
    per_rep = [image_metrics(x["images"], ref) for x in reps]
    m = {k: float(np.mean([x[k] for x in per_rep])) for k in per_rep[0] if k != "per_view"}
    st = r["stats"]
    geo = float(st.get("seconds_setting_geometry", 0.0))
    return {
        **m,
        "mse_per_repeat": [x["mse"] for x in per_rep],
        "spp": float(np.mean([x["spp"] for x in reps])),
        "spp_per_frame": st.get("spp"),
        "seconds": float(np.mean([x["seconds"] for x in reps])),
        "warmup_s": warmup_s,
        "passes": st.get("passes"),
        "time_steps_per_pass": st.get("time_steps_per_pass"),
        "samples_per_time_step": st.get("samples_per_time_step"),
        "seconds_setting_geometry": geo,
        "geometry_share": geo / r["seconds"] if r["seconds"] else None,
        "contributions_per_path": st.get("contributions_per_path"),
        "shared_outside_shutter": st.get("shared_outside_shutter"),
        "kept_by_roulette": st.get("kept_by_roulette"),
        "nonfinite_samples": st.get("nonfinite_samples"),
    }


def run_shutter(index: int, shutter: float, args, log) -> dict:
    """One shutter fraction's entry of the results file."""
    shot = load(args, shutter)
    observers = shot.observers
    log(f"shutter {shutter:g}: {len(observers)} frames at {args.resolution}^2, {args.seconds:g} s")
    names = list(METHODS) + (["multiview-shifted"] if shutter in args.shifted_at else [])
    warmup, reps = timed_runs(index, names, shot, args, log)

    spp_ind = float(np.mean([r["spp"] for r in reps["independent"]]))
    want = args.reference_spp or args.reference_factor * spp_ind
    ref_spp = max(8, 8 * math.ceil(want / 8))
    ref = get_reference(shot, reference_key(args, shot, ref_spp), args.no_cache, log)

    methods = {m: method_figures(reps[m], warmup[m], ref) for m in names}
    ind, mv = methods["independent"], methods["multiview"]
    ratios = {k: ratio(ind[k], mv[k]) for k in ("mse", "relmse", "mse_raw", "relmse_raw")}
    shifted = methods.get("multiview-shifted")
    if shifted is not None:
        ratios["mse_shifted"] = ratio(ind["mse"], shifted["mse"])
        ratios["relmse_shifted"] = ratio(ind["relmse"], shifted["relmse"])
    entry = {
        "shutter": shutter,
        "rig": shot.rig,
        "observers": len(observers),
        "frame_times": [[o.t0, o.t1] for o in observers],
        **methods,
        "ratios": ratios,
        # The target is the built-in scene's (the motion benchmark's); other scenes have none.
        "target": TARGET_RATIO if shutter == TARGET_SHUTTER and args.scene == SCENE else None,
        "reference": {
            "spp": ref["spp_actual"],
            "spp_over_independent": ref["spp_actual"] / spp_ind if spp_ind else None,
            "seconds": ref["seconds"],
            "cached": ref["cached"],
            "ref_var_over_multiview_mse_raw": mv["mse_ref_var"] / mv["mse_raw"]
            if mv["mse_raw"]
            else None,
        },
        "peak_rss_mib": peak_rss_mib(),
    }
    if entry["target"] is not None and ratios["mse"] is not None:
        entry["target_met"] = ratios["mse"] >= entry["target"]
    if shifted is not None:
        log(f"  shifted: MSE {shifted['mse']:.3e} ratio {fmt(ratios['mse_shifted'])}")
    log(
        f"  MSE ind {ind['mse']:.3e} mv {mv['mse']:.3e} ratio {fmt(ratios['mse'])}, relMSE "
        f"ratio {fmt(ratios['relmse'])}, contrib/path {mv['contributions_per_path']}, "
        f"outside shutter {mv['shared_outside_shutter']}"
    )
    return entry


def render_markdown(data: dict) -> str:
    m = data["machine"]
    rig = data.get("rig", f"frames:{FRAMES}:{FPS}:SHUTTER")
    target = ""
    if any(e["target"] is not None for e in data["shutters"]):
        target = f"Target: MSE ratio >= {TARGET_RATIO:g} at SHUTTER = {TARGET_SHUTTER:g}. "
    out = [
        f"### Motion: independent vs multi-view, {data['backend']} ({m['variant']})\n\n",
        f"{data.get('scene_label', SCENE)}, rig `{rig}`, {data['resolution']}x"
        f"{data['resolution']} per frame, {data['seconds']:g} s per method, "
        f"{data.get('repeats', 1)} repetition(s) (metrics averaged; after an untimed "
        f"warm-up), sampler `{SAMPLER}`, max depth {data['max_depth']}. Reference: independent, "
        f"two halves with different seeds, about {data['reference_factor']:g} x the "
        "independent spp. MSE corrected: `mean((x-ref)^2) - mean((h1-h2)^2)/4`, mean over "
        "the frames. Ratio = independent / multi-view (> 1: multi-view better). "
        f"{target}"
        "spp = native samples per pixel per frame (merged frames: each also receives "
        "those of the frames open with it, see contrib. / path). s / step = native "
        "samples per pixel in one time step. Shifted = multi-view with the frames not "
        "merged (MSE and relMSE ratios). "
        "Geometry share = seconds setting the geometry / wall time of that render.\n\n",
    ]
    headers = [
        "shutter",
        "spp ind",
        "spp mv",
        "s ind / mv",
        "MSE ratio",
        "relMSE ratio",
        "MSE ratio (raw)",
        "shifted ratios",
        "s / step ind / mv",
        "contrib. / path",
        "shared outside shutter",
        "geometry share ind / mv",
        "target",
    ]
    rows = []
    for e in data["shutters"]:
        ind, mv, r = e["independent"], e["multiview"], e["ratios"]
        tgt = "—"
        if e["target"] is not None:
            tgt = f">= {e['target']:g}: " + ("met" if e.get("target_met") else "NOT met")
        rows.append(
            [
                f"{e['shutter']:g}",
                f"{ind['spp']:.1f}",
                f"{mv['spp']:.1f}",
                f"{ind['seconds']:.1f} / {mv['seconds']:.1f}",
                fmt(r["mse"]),
                fmt(r["relmse"]),
                fmt(r["mse_raw"]),
                f"{fmt(r['mse_shifted'])} / {fmt(r['relmse_shifted'])}"
                if "mse_shifted" in r
                else "—",
                f"{ind.get('samples_per_time_step')} / {mv.get('samples_per_time_step')}",
                fmt(mv["contributions_per_path"]),
                str(mv["shared_outside_shutter"]),
                f"{100 * ind['geometry_share']:.1f} % / {100 * mv['geometry_share']:.1f} %",
                tgt,
            ]
        )
    out.append(markdown_table(headers, rows))
    out.append("\nAbsolute values and references:\n\n")
    headers = ["shutter", "method", "MSE raw", "ref var", "MSE corr.", "relMSE corr.",
               "ref spp", "ref s", "cached"]  # fmt: skip
    rows = []
    for e in data["shutters"]:
        for method in (m for m in VARIANTS if m in e):
            x = e[method]
            rows.append(
                [
                    f"{e['shutter']:g}", method, sci(x["mse_raw"]), sci(x["mse_ref_var"]),
                    sci(x["mse"]), sci(x["relmse"]), f"{e['reference']['spp']:.0f}",
                    f"{e['reference']['seconds']:.1f}", "yes" if e["reference"]["cached"] else "no",
                ]
            )  # fmt: skip
    out.append(markdown_table(headers, rows))
    out.append(machine_line(m))
    return "".join(out)


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv)
    faulthandler.enable()
    variant = select_backend(args.backend)

    def log(msg: str) -> None:
        print(msg, flush=True)

    t_start = time.perf_counter()
    data = {
        "benchmark": "motion",
        "backend": args.backend,
        "variant": variant,
        "scene": args.scene if not _is_file(args.scene) else _scene_key(args.scene),
        "frames": args.frames,
        "fps": frame_rate(args),
        "sampler": SAMPLER,
        "resolution": args.resolution,
        "seconds": args.seconds,
        "repeats": args.repeats,
        "max_depth": args.max_depth,
        "reference_factor": args.reference_factor,
        "machine": machine_info(variant),
        "shutters": [],
    }
    if _is_file(args.scene):
        data["scene_label"] = f"glTF shot `{Path(args.scene).name}` (bench/gltf_shot.py)"
        data["rig"] = rig_spec(args, 1.0).rsplit(":", 1)[0] + ":SHUTTER"
    stem = f"{args.stem}-{args.backend}"
    for i, shutter in enumerate(args.shutters):
        data["shutters"].append(run_shutter(i, shutter, args, log))
        data["wall_seconds"] = time.perf_counter() - t_start
        data["timestamp"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        if not args.no_write:
            write_json(args.out_dir / f"{stem}.json", data)
            write_text(args.out_dir / f"{stem}.md", render_markdown(data))
    md = render_markdown(data)
    print("\n" + md, flush=True)
    log(f"total {time.perf_counter() - t_start:.0f} s")
    return data


if __name__ == "__main__":
    main()
