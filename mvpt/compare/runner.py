"""``compare(job, options)``: render every method at equal time, measure, write the report.

Steps: load the scene, its animation and the observers as ``mvpt render``
does (:func:`mvpt.api._load`: the import options, the job's or the scene's
animation; every method and the reference render it); check a given
reference (before any render, so a wrong one fails fast); warm up every method (one untimed pass,
which includes JIT compilation: :func:`~mvpt.compare.equal_time.warm_up` for
ours); get the reference (given, cached, or a long independent render of
``reference_factor`` x S, or ``reference_spp``); a short trial of Mitsuba's
samplers at the first budget keeps the better one; then each method renders at
every budget (S/4, S/2, S, or only S), interleaved by budget, our methods in
turn, a pass of each at a time (:func:`~mvpt.compare.equal_time.in_turn`: each
counts its own time, the same machine load for all); with ``repeats`` R, R - 1
more renders of each at S, in turn, and the errors at S are the means of the R;
errors (per pixel, of
8 x 8 block means, and their shares by pixel class: the classes are traced once,
before the warm-up), speed-ups, plots, ``summary.json``/``.md`` and ``report.html``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..denoise import denoise_views
from ..denoise import unavailable as denoise_unavailable
from ..errors import MvptError
from ..job import Job
from . import equal_time, metrics, reference
from .equal_time import Run
from .methods import MITSUBA_SAMPLERS, MitsubaPath, has_adaptive, settings_for

LABELS = {
    "path": "Mitsuba path",
    "independent": "mvpt independent",
    "multiview": "mvpt multi-view",
    "multiview-adaptive": "mvpt multi-view, adaptive",
}
#: Stats of our methods carried into the summary.
STAT_KEYS = (
    "candidate_shifts",
    "passed_cheap_tests",
    "visible",
    "kept_by_roulette",
    "paths",
    "contributions",
    "contributions_per_path",
    "seconds_split",
    "passes",
    "nonfinite_samples",
    "seen_emission",
    "unshared_paths",
    "share_choice",
)


def _stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


@dataclass
class CompareOptions:
    """``seconds``: the equal time budget S (default: the job's ``render.time``)."""

    seconds: float | None = None
    out: str | None = None
    reference_dir: str | None = None
    reference_spp: int | None = None
    reference_factor: float = 8.0
    curves: bool = True
    adaptive: bool = False
    use_cache: bool = True
    #: Renders of every method at S (seeds apart); the errors at S are their means.
    repeats: int = 1
    #: Also measure every method after denoising (Open Image Denoise, when installed).
    denoise: bool = True


def _budgets(seconds: float, curves: bool) -> list[float]:
    return [seconds / 4, seconds / 2, seconds] if curves else [seconds]


def _evaluate(
    run: Run, ref: reference.Reference, observers, classes: dict, features=None, flip=False
) -> tuple[dict, dict | None]:
    """Errors per view and overall, with the error shares of the pixel ``classes``;
    with ``features`` (the denoiser's, per view) the errors after denoising too;
    ``flip``: the HDR-FLIP error (of the denoised views too), measured at S only
    (it costs a tenth of a second a call).  Returns (errors, the denoised views or None)."""
    per_view, sums = {}, []
    denoised = denoise_views(run.images, features) if features is not None else None
    for o in observers:
        halves = (ref.halves[0][o.name], ref.halves[1][o.name]) if ref.halves else None
        x, r = run.images[o.name], ref.images[o.name]
        per_view[o.name] = metrics.view_errors(x, r, halves)
        per_view[o.name]["spp"] = run.spp[o.name]
        sums.append(metrics.error_sums(x, r, classes[o.name]))
        per_view[o.name]["error_share"] = metrics.error_share(sums[-1:])
        if denoised is not None:
            per_view[o.name]["denoised"] = metrics.view_errors(denoised[o.name], r, halves)
    pixels = {o.name: o.pixel_count for o in observers}
    overall = metrics.overall(per_view, pixels) | {"error_share": metrics.error_share(sums)}
    refs = [ref.images[o.name] for o in observers]
    if flip:
        overall["flip"] = metrics.flip([run.images[o.name] for o in observers], refs)
    if denoised is not None:
        dn = {n: v["denoised"] for n, v in per_view.items()}
        overall["denoised"] = metrics.overall(dn, pixels)
        if flip:
            overall["denoised"]["flip"] = metrics.flip([denoised[o.name] for o in observers], refs)
    return {"per_view": per_view, "overall": overall}, denoised


def _merge_repeats(runs: list[Run], evals: list[dict], repeats: int, ref) -> None:
    """The last ``repeats`` runs (all at S) become one: mean errors, seconds and spp,
    the first one's images and stats; each repeat's overall errors are kept, and the
    errors from the spread between the repeats (``seeds``, no reference: metrics.seed_errors)."""
    rs, es = runs[-repeats:], evals[-repeats:]
    merged = metrics.mean_errors(es)
    merged["overall"]["seeds"] = metrics.seed_errors([r.images for r in rs], ref.images)
    merged["overall"]["repeats"] = [
        {"seconds": r.seconds, **{k: e["overall"][k] for k in ("mse", "relmse", "block_mse")}}
        for r, e in zip(rs, es, strict=True)
    ]
    spp = {k: float(np.mean([r.spp[k] for r in rs])) for k in rs[0].spp}
    seconds = float(np.mean([r.seconds for r in rs]))
    runs[-repeats:] = [replace(rs[0], seconds=seconds, spp=spp)]
    evals[-repeats:] = [merged]


def _get_reference(options, scene, observers, settings, key, seconds, log, animation):
    if options.reference_spp is not None:
        budget = {"spp": int(options.reference_spp)}
    else:
        budget = {"seconds": options.reference_factor * seconds}
    if options.use_cache:
        ref = reference.cached(key, budget)
        if ref is not None:
            log(f"reference: cached ({ref.path}, {ref.meta.get('spp', 0):.0f} spp)")
            return ref
    what = f"{budget['spp']} spp" if "spp" in budget else f"{budget['seconds']:g} s"
    log(f"reference: rendering {what} with the independent method ...")
    ref = reference.render(scene, observers, settings, key, budget, log, animation)
    if options.use_cache:
        ref.path = reference.save(reference.cache_root() / reference.job_hash(key), ref)
    return ref


def _seconds(options: CompareOptions, settings) -> float:
    """The equal time budget S, after the options are checked."""
    seconds = options.seconds if options.seconds is not None else settings.time
    if seconds is None:
        raise MvptError("give the equal time budget in seconds, e.g. --time 10", key="--time")
    if not seconds > 0:
        raise MvptError(f"must be > 0 seconds, got {seconds:g}", key="--time")
    if options.repeats < 1:
        raise MvptError(f"must be >= 1, got {options.repeats}", key="--repeats")
    if options.reference_spp is not None and options.reference_spp < 2:
        raise MvptError("must be >= 2 (two halves)", key="--reference-spp")
    if not options.reference_factor > 0:
        raise MvptError("must be > 0", key="--reference-factor")
    return seconds


def _given_reference(options: CompareOptions, key: dict, observers):
    """The ``--reference`` folder, checked against the job; None when not given."""
    if not options.reference_dir:
        return None
    folder = Path(options.reference_dir)
    if not folder.is_dir():
        raise MvptError(f"{folder} is not a folder", key="--reference")
    given = reference.load(folder)
    reference.check(given, key, observers)
    return given


def _notes(options: CompareOptions, animation, observers, log) -> tuple[list[str], bool]:
    """(notes for the summary, whether the adaptive method is compared)."""
    from ..integrators.timing import needs_time

    notes = []
    moving = animation is not None and not animation.is_static
    adaptive = options.adaptive and has_adaptive()
    if options.adaptive and not adaptive:
        notes.append("--adaptive: the adaptive multi-view method is not available yet")
    if adaptive and needs_time(observers, moving):
        adaptive = False
        notes.append(
            "--adaptive: adaptive sampling of animations or of differing shutters is not"
            " available yet"
        )
    if moving:
        notes.append(
            "the scene is animated: every method renders it moving (Mitsuba's path at the"
            " time steps of mvpt's motion passes, the scene posed at each); the pixel"
            " classes of the error shares are the scene's as loaded"
        )
    for n in notes:
        log("mvpt: note: " + n)
    return notes, adaptive


def _denoiser_features(
    options: CompareOptions, settings, scene, observers, animation, notes: list, log
):
    """The first-hit features every method's views are denoised with (computed
    once: the same for all), or None without ``denoise`` or a denoiser."""
    if not options.denoise:
        return None
    why = denoise_unavailable()
    if why is not None:
        notes.append(f"no errors after denoising: {why}")
        log("mvpt: note: " + notes[-1])
        return None
    from ..integrators import denoiser_features
    from ..integrators.renderer import bound_animation

    with bound_animation(animation, scene) as bound:
        return denoiser_features(
            scene, observers, settings.aov_spp, settings.seed, settings.wavefront_size, bound
        )


def _sampler_trial(paths: dict, budget: float, seed: int, ref, observers, classes, log):
    """Mitsuba's samplers for the first budget: ({sampler: (run, errors)}, the better one)."""
    trial = {}
    for s, p in paths.items():
        r = p.render(seconds=budget, seed=seed)
        trial[s] = (r, _evaluate(r, ref, observers, classes)[0])
    best = min(trial, key=lambda s: trial[s][1]["overall"]["mse"])
    rmse = ", ".join(f"{s} RMSE {trial[s][1]['overall']['rmse']:.4g}" for s in trial)
    log(f"compare: Mitsuba samplers at {budget:.3g} s: {rmse}; keeping {best}")
    return trial, best


def compare(job: Job, options: CompareOptions, log=_stderr) -> dict:
    """Run the comparison; writes into ``options.out`` and returns the summary dict."""
    seconds = _seconds(options, job.settings.validate())
    from ..api import _load

    # As mvpt render loads a job (import options, the job's or the scene's animation).
    settings, variant, loaded, animation, observers = _load(job)
    key = reference.job_key(
        loaded.source, job.params, observers, settings.max_depth, animation, job.envmap,
        job.animation_name,
    )  # fmt: skip
    given = _given_reference(options, key, observers)
    notes, adaptive = _notes(options, animation, observers, log)
    scene = loaded.scene
    ours = ["independent", "multiview"] + (["multiview-adaptive"] if adaptive else [])

    def ours_for(budget: float, seed: int) -> list:
        return [settings_for(settings, n, seconds=budget, seed=seed) for n in ours]

    paths = {
        s: MitsubaPath(
            scene, observers, s, settings.max_depth, settings.rr_depth, animation=animation
        )
        for s in MITSUBA_SAMPLERS
    }
    classes = metrics.pixel_classes(scene, observers)
    features = _denoiser_features(options, settings, scene, observers, animation, notes, log)
    log(f"compare: {loaded.name}, {len(observers)} views, {seconds:g} s per method; warming up")
    equal_time.warm_up(scene, observers, ours_for(equal_time.WARM_UP_SECONDS, 10_000), animation)
    for p in paths.values():
        p.render(spp=4, seed=10_000)

    ref = given or _get_reference(options, scene, observers, settings, key, seconds, log, animation)
    budgets = _budgets(seconds, options.curves)
    runs: dict[str, list[Run]] = {n: [] for n in ["path", *ours]}
    evals: dict[str, list[dict]] = {n: [] for n in runs}
    trial, best = _sampler_trial(paths, budgets[0], settings.seed, ref, observers, classes, log)
    # Every budget, then the repeats at S: one round of every method each.
    rounds = [(b, settings.seed + j) for j, b in enumerate(budgets)]
    rounds += [(seconds, settings.seed + 1000 * i) for i in range(1, options.repeats)]
    # The denoised views of the run the report shows: the first at S (_merge_repeats keeps it).
    denoised: dict[str, dict] | None = {} if features is not None else None

    def evaluate(name: str, r: Run, j: int, at_s: bool) -> None:
        errors, views = _evaluate(r, ref, observers, classes, features, at_s)
        runs[name].append(r)
        evals[name].append(errors)
        if denoised is not None and j == len(budgets) - 1:
            denoised[name] = views

    for j, (b, seed) in enumerate(rounds):
        at_s = b == seconds
        r = trial[best][0] if j == 0 else paths[best].render(seconds=b, seed=seed)
        evaluate("path", r, j, at_s)
        for r in equal_time.in_turn(scene, observers, ours_for(b, seed), animation, names=ours):
            evaluate(r.method, r, j, at_s)
        log(f"compare: round {j + 1} of {len(rounds)} ({b:.3g} s) done")
    if options.repeats > 1:
        for n in runs:
            _merge_repeats(runs[n], evals[n], options.repeats, ref)

    from .summary import build, write

    summary = build(
        job=job, loaded=loaded, observers=observers, variant=variant, seconds=seconds,
        budgets=budgets, runs=runs, evals=evals, ref=ref, key=key,
        sampler_trial={s: trial[s][1]["overall"] for s in trial}, best_sampler=best,
        labels=LABELS, stat_keys=STAT_KEYS, notes=notes,
        pixel_share=metrics.pixel_share(classes),
    )  # fmt: skip
    out = Path(options.out or Path("out") / f"compare-{loaded.name}")
    write(out, summary, runs, ref, observers, denoised)
    log(f"compare: wrote {out}/report.html, summary.json, summary.md")
    return summary
