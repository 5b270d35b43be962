"""Whether sharing pays, chosen per render from a pilot of its own (``share_choice``).

Time-budget renders of the multi-view method (static or motion, not adaptive,
not on workers) with ``share_choice = "measured"`` first render a short
pilot of each candidate (:data:`CANDIDATES`: the multi-view method as set,
the independent method), each a renderer of its own with a seed of its own
(:func:`pilot_seed`): passes of 1, 1, 2, 2, 4, 4, ... spp (PILOT_PLAN) while
they fit in PILOT_SHARE of the budget, at least the first two.  Where the
first pilot (the independent method's) took more than a third of PILOT_CAP of
the budget, the other is not rendered and the render shares: a pass's fixed
cost (tracing its kernels) is then too large a share of this budget for
pilots to pay.  From each pilot:

- its variance per spp, per pixel, from its two half films
  (:func:`mvpt.adaptive.half_error`, unsmoothed: E[(A - B)^2] = sigma^2 (1/n_a + 1/n_b)),
  in luminance, linear and relative (over the pixel's value squared, from all
  the pilots' images smoothed, + 1e-2, as comparisons judge it), averaged over
  every pixel of every view;
- its cost per pass, a + b spp: b the kernels' execution seconds per spp
  (Dr.Jit's kernel history, mvpt.kernels), a the rest of a pass's seconds
  (tracing and launching its kernels; the first pass, which compiles, left out).

The pilots render every view on a film of half the width and height (a
quarter of the pixels, the same cameras; b scaled back by the pixel ratio):
their fixed costs and set-up stay, their per-spp work shrinks.  The side
estimators' films are not in the half films: the multi-view pilot renders
no unshared paths (mvpt.integrators.unshared), neither their cost nor
their gain enters its figures.

The predicted MSE at the budget is variance / spp, the spp those that fit in
the time left.  The candidate with the least product of its predicted linear
and relative MSE is chosen (both errors are judged; for two candidates this is
also the one whose worse ratio to the other is smaller), and renders what is
left of the budget with the render's own seed; the pilots' samples are
discarded.  The choice is a function of the pilots' samples and timings only,
which are independent of the final render's random numbers: the image is
unbiased whichever is chosen (docs/derivations.md, "The share choice").

With ``share_choice = "spread"`` (the default) no pilot is rendered: where the
views' optical axes are, on median, more than SPREAD_MAX_DEGREES from their
nearest neighbour's (:func:`axis_spread`: spheres of few views, wide orbits),
or more than SPREAD_MAX_DEGREES_MANY in a rig of more than MANY_VIEWS views
(spheres and hemispheres of captures), the render is the independent
method's, else it shares.  A shared contribution
is worth less the further apart the two views are, and at that spread less
than it costs (docs/tuning.md, "share_choice").  The rule reads the observers
only, so the image is unbiased either way.

The choice is recorded in stats.json (``share_choice``) and in a checkpoint's
state; ``--resume`` reuses it.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from contextlib import closing
from dataclasses import dataclass, replace

import numpy as np

from ..adaptive import _box3, half_error, luminance
from ..errors import MvptError
from ..job import RenderSettings
from ..kernels import kernel_log
from .schedule import PASSES_PER_BUDGET
from .wavefront import chunk_seed

#: The candidates, by name: the settings they change; piloted in this order
#: (the independent method's pilot is the cheaper: it says first whether the
#: pilots fit in PILOT_CAP).
CANDIDATES: dict[str, dict] = {"independent": {"method": "independent"}, "multiview": {}}
#: Each pilot's share of the budget: its passes of PILOT_PLAN (pairs, one pass
#: of each pair per half film) go on while the next pair fits in it; the first
#: pair always (two half films; its second pass is timed, the first compiles).
PILOT_SHARE = 0.03
#: The most all pilots may take of the budget: where the first pilot took more
#: than PILOT_CAP / FIRST_PILOT_PARTS of it, the rest are not rendered and the
#: render shares (the multi-view pilot costs about twice the first: a pass pays
#: for tracing its kernels, more of them).
PILOT_CAP = 0.1
FIRST_PILOT_PARTS = 3
PILOT_PLAN = (1, 1, 2, 2, 4, 4, 8, 8, 16, 16, 32, 32)
#: The pilots' films: 1 / PILOT_SCALE of the render's width and height (where
#: that leaves PILOT_MIN_FILM pixels a side), the same cameras.
PILOT_SCALE = 2
PILOT_MIN_FILM = 16
#: The relative MSE's eps, as comparisons judge it (mvpt.compare.metrics.REL_EPS:
#: that package imports this one).
REL_EPS = 1e-2
#: Chunk index of the pilots' seed (a function of the render's seed).
PILOT_SEED = 0x51A7C0DE
#: share_choice "spread": views whose axes are, on median, further than this
#: (degrees) from their nearest neighbour's render independently ...
SPREAD_MAX_DEGREES = 30.0
#: ... and further than this in a rig of more than MANY_VIEWS views (measured
#: when such rigs ran in stages): a capture around an object shares no more,
#: an array of views (a quilt, a light-field grid) does.
SPREAD_MAX_DEGREES_MANY = 5.0
MANY_VIEWS = 25
#: A deliberately broken choice, for the test that must fail on it: the chosen
#: candidate's pilot kept in the image (weights that depend on the choice).
BROKEN_KEEP_PILOT = False

_warned: set[str] = set()


def _chooses(settings: RenderSettings, observers) -> str | None:
    """The share choice a render of ``settings`` makes ("measured", "spread"), None
    where it makes none (it shares)."""
    s = settings.for_observers(observers)
    makes = (
        s.share_choice != "always"
        and s.shares_paths
        and s.time is not None
        and not s.adaptive
        and len(observers) > 1
    )
    return s.share_choice if makes else None


def measures(settings: RenderSettings, observers) -> bool:
    """Whether a render of ``settings`` pilots the candidates (share_choice measured)."""
    return _chooses(settings, observers) == "measured"


def axis_spread(observers) -> float:
    """The median over views of the angle (degrees) between its optical axis and
    its nearest neighbour's: 0 for parallel axes (stereo pairs, grids, quilts),
    about 34 for a sphere of 32 views."""
    axes = np.array([np.subtract(o.target, o.origin) for o in observers], dtype=np.float64)
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    cos = axes @ axes.T
    np.fill_diagonal(cos, -1.0)
    return float(np.degrees(np.median(np.arccos(np.clip(cos.max(axis=1), -1.0, 1.0)))))


def by_spread(settings: RenderSettings, observers) -> ShareChoice:
    """share_choice "spread": independent where the axes are spread wider than
    SPREAD_MAX_DEGREES (SPREAD_MAX_DEGREES_MANY for a rig of more than MANY_VIEWS), else
    multiview."""
    spread = axis_spread(observers)
    many = len(observers) > MANY_VIEWS
    limit = SPREAD_MAX_DEGREES_MANY if many else SPREAD_MAX_DEGREES
    figures = {"axis_spread_degrees": spread, "max_degrees": limit, "many_views": many}
    rig = f"{len(observers)} views"
    apart = f"their axes {spread:.3g} degrees from their nearest neighbour's (median)"
    if spread > limit:
        reason = f"independent: {rig}, {apart}, more than {limit:g}: sharing does not pay"
        return ShareChoice("independent", figures, reason)
    return ShareChoice("multiview", figures, f"multiview: {rig}, {apart}, at most {limit:g}")


def pilot_seed(seed: int) -> int:
    """The pilots' seed: none of their random numbers is one of the render's."""
    return chunk_seed(seed, 0, PILOT_SEED) & 0x7FFFFFFF


@dataclass
class ShareChoice:
    """What was chosen, the pilots' figures and why; ``pilot_seconds``: their wall time."""

    chosen: str
    candidates: dict
    reason: str
    pilot_seconds: float = 0.0
    pilot_compile_seconds: float = 0.0

    def settings(self, settings: RenderSettings) -> RenderSettings:
        """``settings`` as the chosen candidate renders them."""
        return replace(settings, **CANDIDATES[self.chosen])

    def as_dict(self) -> dict:
        return {
            "chosen": self.chosen,
            "candidates": self.candidates,
            "reason": self.reason,
            "pilot_seconds": self.pilot_seconds,
            "pilot_compile_seconds": self.pilot_compile_seconds,
        }

    @staticmethod
    def from_dict(d: dict) -> ShareChoice:
        if d.get("chosen") not in CANDIDATES:
            raise MvptError(f"the checkpoint's share choice {d.get('chosen')!r} is unknown")
        return ShareChoice(
            d["chosen"],
            dict(d.get("candidates") or {}),
            str(d.get("reason", "")),
            float(d.get("pilot_seconds", 0.0)),
            float(d.get("pilot_compile_seconds", 0.0)),
        )


def pilot_settings(settings: RenderSettings) -> dict[str, RenderSettings]:
    """Each candidate's pilot settings, by name (its own seed, PILOT_PLAN's spp;
    no unshared paths: their film is not in the half films, their cost would be)."""
    pilot = replace(
        settings, time=None, spp=sum(PILOT_PLAN), seed=pilot_seed(settings.seed), quiet=True,
        share_choice="always", multiview=replace(settings.multiview, unshared_paths=False),
    )  # fmt: skip
    return {name: replace(pilot, **changes) for name, changes in CANDIDATES.items()}


def warm_up_jobs(settings: RenderSettings, observers: list) -> list[tuple[RenderSettings, list]]:
    """What an untimed warm-up renders, besides the render itself, so that a
    measured choice compiles nothing inside its budget whatever it chooses: one
    pass of every pilot on its films (half-size films are kernels of their
    own) and of every candidate on the render's."""
    if not measures(settings, observers):
        return []
    films, _ = pilot_observers(observers)
    pilots = [(replace(s, spp=PILOT_PLAN[0]), films) for s in pilot_settings(settings).values()]
    one = replace(settings, time=None, spp=PILOT_PLAN[0], share_choice="always")
    return pilots + [(replace(one, **changes), observers) for changes in CANDIDATES.values()]


def pilot_observers(observers: list) -> tuple[list, float]:
    """The pilots' observers: every film at 1 / PILOT_SCALE of its width and
    height where all are at least PILOT_MIN_FILM pixels a side after it (the
    same cameras and views), else as they are; and the ratio of the render's
    pixels to theirs."""
    if min(min(o.width, o.height) for o in observers) < PILOT_SCALE * PILOT_MIN_FILM:
        return observers, 1.0
    scaled = []
    for o in observers:
        pp = o.principal_point
        scaled.append(
            replace(
                o,
                width=max(1, o.width // PILOT_SCALE),
                height=max(1, o.height // PILOT_SCALE),
                principal_point=None if pp is None else (pp[0] / PILOT_SCALE, pp[1] / PILOT_SCALE),
            )  # fmt: skip
        )
    ratio = sum(o.pixel_count for o in observers) / sum(o.pixel_count for o in scaled)
    return scaled, ratio


def _mean_luminance(renderer, images_a, images_b) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Per global pixel, the luminance of a pilot's image (its two halves'
    images by their spp), and each view's (height, width)."""
    a, b = renderer.halves
    parts = []
    for o in renderer.observers:
        mean = (a.spp * images_a[o.name] + b.spp * images_b[o.name]) / (a.spp + b.spp)
        parts.append(luminance(mean))
    return np.concatenate([p.ravel() for p in parts]), [p.shape for p in parts]


def pilot_figures(pilots: dict, pixel_ratio: float) -> dict:
    """Per pilot (``pilots``: name -> (renderer, timings), timings (spp, seconds,
    execution seconds) per pass): its variance per spp, mean over all pixels,
    linear and relative (luminance; over the square of the mean of all pilots'
    images smoothed over 3 x 3 pixels, + REL_EPS: one denominator for every
    candidate, less noisy than a pilot's own few spp), and the render's cost
    per pass, a + b spp: b from the kernels' execution seconds per spp (times
    ``pixel_ratio``), a the rest of a pass's seconds (tracing, launching), the
    first pass (it compiles) left out."""
    # Each pilot's half images, developed once for the mean and the variance.
    images = {name: tuple(h.images() for h in r.halves) for name, (r, _) in pilots.items()}
    means = [_mean_luminance(r, *images[name]) for name, (r, _) in pilots.items()]
    shapes = means[0][1]
    mean = sum(m for m, _ in means) / len(means)
    parts, offset = [], 0
    for shape in shapes:
        n = int(np.prod(shape))
        parts.append(_box3(mean[offset : offset + n].reshape(shape)).ravel())
        offset += n
    denominator = np.concatenate(parts) ** 2 + REL_EPS
    out = {}
    for name, (renderer, timings) in pilots.items():
        a, b = renderer.halves
        # half_error is |A - B| / 2: sigma^2 = 4 err^2 / (1/n_a + 1/n_b).
        scale = 4.0 / (1.0 / a.spp + 1.0 / b.spp)
        err = half_error(*images[name], renderer.cameras, relative=False, smooth=False)
        err = err.astype(np.float64)
        # (The first pass also runs the set-up's kernels, evaluated lazily, and compiles.)
        timed = timings[1:]
        executed = sum(t[2] for t in timed)
        if executed > 0:
            per_spp = executed / sum(t[0] for t in timed) * pixel_ratio
            fixed = max(sum(seconds - ex for _, seconds, ex in timed) / len(timed), 0.0)
        else:  # (no execution times: a backend without them)
            fixed, per_spp = renderer.pass_cost()
            per_spp *= pixel_ratio
        out[name] = {
            "variance": {
                "linear": float(np.mean(err**2) * scale),
                "relative": float(np.mean(err**2 / denominator) * scale),
            },
            "seconds_per_spp": per_spp,
            "fixed_seconds_per_pass": fixed,
            "pilot_spp": [t[0] for t in timings],
        }
    return out


def _next_pair_fits(renderer, done: int, seconds: float, timings) -> bool:
    """Whether the pilot's next pair of passes fits in ``seconds`` at its measured cost."""
    if done >= len(PILOT_PLAN):
        return False
    per_pass = sum(t[1] for t in timings[1:]) / max(sum(t[0] for t in timings[1:]), 1)
    return renderer.seconds + 2 * PILOT_PLAN[done] * per_pass <= seconds


def predict(figures: dict, seconds_left: float) -> dict:
    """The predicted MSE at the budget: variance / the spp that fit in ``seconds_left``
    (about PASSES_PER_BUDGET + 3 passes, each paying the fixed seconds)."""
    fixed, per_spp = figures["fixed_seconds_per_pass"], max(figures["seconds_per_spp"], 1e-12)
    usable = max(seconds_left - (PASSES_PER_BUDGET + 3) * fixed, 0.5 * seconds_left, 1e-9)
    spp = usable / per_spp
    return {
        "spp": spp,
        "linear": figures["variance"]["linear"] / spp,
        "relative": figures["variance"]["relative"] / spp,
    }


def _score(predicted: dict) -> float:
    """log(linear MSE x relative MSE); inf where the pilot's image was not finite."""
    values = (predicted["linear"], predicted["relative"])
    if not all(math.isfinite(v) for v in values):
        return math.inf
    return sum(math.log(max(v, 1e-30)) for v in values)


def choose(make_renderer: Callable, settings: RenderSettings, observers: list) -> ShareChoice:
    """The pilots (each ``make_renderer(settings, observers)``, a Renderer with
    its motion set), their figures, the candidate chosen."""
    budget = settings.time
    films, pixel_ratio = pilot_observers(observers)
    if BROKEN_KEEP_PILOT:  # (kept: the render's own films)
        films, pixel_ratio = observers, 1.0
    t_start = time.perf_counter()
    pilots, seconds, kept = {}, {}, {}
    with kernel_log() as log:
        for name, pilot in pilot_settings(settings).items():
            t0 = time.perf_counter()
            renderer = make_renderer(pilot, films)
            renderer.schedule.plan = list(PILOT_PLAN)
            renderer.schedule.passes_wanted = len(PILOT_PLAN)
            timings = []
            with closing(renderer.passes()) as passes:
                while True:
                    with kernel_log() as pass_log:
                        done = next(passes, None)
                    if done is None:
                        break
                    last = renderer.records[-1]
                    timings.append((last.spp, last.seconds, pass_log.execution_seconds))
                    share = PILOT_SHARE * budget
                    if done % 2 == 0 and not _next_pair_fits(renderer, done, share, timings):
                        break
            pilots[name] = (renderer, timings)
            seconds[name] = time.perf_counter() - t0
            if BROKEN_KEEP_PILOT:
                kept[name] = renderer.sums()
            if len(pilots) == 1 and seconds[name] > PILOT_CAP / FIRST_PILOT_PARTS * budget:
                break
    figures = pilot_figures(pilots, pixel_ratio)
    for name, f in figures.items():
        f["pilot_seconds"] = seconds[name]
    pilot_seconds = time.perf_counter() - t_start
    left = budget - pilot_seconds
    for f in figures.values():
        f["predicted_mse"] = predict(f, left)
    if len(figures) < len(CANDIDATES):
        first = next(iter(figures))
        reason = (
            f"multiview: the {first} pilot alone took {seconds[first]:.3g} s, more than"
            f" {PILOT_CAP / FIRST_PILOT_PARTS:.3g} of the budget: no choice (the pilots"
            f" would take more than {PILOT_CAP:.0%} of it)"
        )
        return ShareChoice("multiview", figures, reason, pilot_seconds, log.compile_seconds)
    scores = {name: _score(f["predicted_mse"]) for name, f in figures.items()}
    chosen = _pick(scores)
    choice = ShareChoice(
        chosen, figures, _reason(chosen, figures), pilot_seconds, log.compile_seconds
    )
    if BROKEN_KEEP_PILOT:
        choice.kept = kept[chosen]
    return choice


def _pick(scores: dict[str, float]) -> str:
    """The candidate of the least score (ties: multiview)."""
    return min(scores, key=lambda n: (scores[n], n != "multiview"))


def _reason(chosen: str, figures: dict) -> str:
    other = next(n for n in figures if n != chosen)
    a, b = figures[chosen]["predicted_mse"], figures[other]["predicted_mse"]

    def ratio(key: str) -> str:
        return f"{a[key] / b[key]:.3g}" if b[key] > 0 else "inf"

    return (
        f"{chosen}: predicted {ratio('linear')}x the linear and {ratio('relative')}x the"
        f" relative MSE of {other} at the budget (the least product of the two)"
    )


def chosen_renderer(
    make_renderer: Callable, settings: RenderSettings, observers, resumed=None, workers=False
):
    """The Renderer of a render (``make_renderer(settings, observers)``), its share choice
    made, or reused from ``resumed`` (the checkpoint's sums being resumed);
    ``workers``: passes on Ray workers, where the render shares always (said once)."""
    mode = _chooses(settings, observers)
    if mode is None:
        return make_renderer(settings, observers)
    if mode == "spread" and not workers:
        choice = by_spread(settings, observers)
        if choice.chosen != "multiview" and not settings.quiet and resumed is None:
            print(f"mvpt: {choice.reason} (--share-choice always shares)", file=sys.stderr)
        renderer = make_renderer(choice.settings(settings), observers)
        renderer.share_choice = choice
        return renderer
    if workers:
        line = (
            f"share_choice {mode} is not made on workers: the multi-view method shares"
            " throughout (share_choice always)"
        )
        if line not in _warned:
            _warned.add(line)
            print(f"mvpt: warning: {line}", file=sys.stderr)
        renderer = make_renderer(settings, observers)
        renderer.share_choice = ShareChoice("multiview", {}, "workers: not measured")
        return renderer
    if resumed is not None:
        recorded = resumed.state.get("share_choice")
        if recorded is None:
            raise MvptError(
                "--resume: the checkpoint records no share choice; render again without --resume",
                key="share_choice",
            )
        choice = ShareChoice.from_dict(recorded)
    else:
        choice = choose(make_renderer, settings, observers)
    renderer = make_renderer(choice.settings(settings), observers)
    renderer.share_choice = choice
    if resumed is None:
        # The pilots count against the budget (Renderer.passes counts self.seconds).
        renderer.seconds = choice.pilot_seconds
        renderer.compile_seconds = choice.pilot_compile_seconds
        if BROKEN_KEEP_PILOT:
            renderer.add_sums(choice.kept)
    return renderer
