"""The pass schedule: how many passes, of how many samples, with which seeds and strata.

Three modes (:class:`Schedule`):

- spp mode: one pass of ``settings.spp``, or two equal half passes and the
  remainder where the weight-sum control variate needs both half films;
- time mode: two passes of TIME_MODE_PASS_SPP (fewer where those would
  cost more than FIRST_PASS_PATHS independent paths) and one of twice that, then
  passes as large as fit in 1 / PASSES_PER_BUDGET of the budget (or larger,
  where a pass's fixed cost would be more than FIXED_COST_SHARE of it), the
  last one cut to the time left;
- adaptive: passes of TIME_MODE_PASS_SPP per pixel on average, the first
  PILOT_PASSES uniform, then from the sample map, until the spp, the time or
  the target error.

Motion passes are each a sequence of time steps (:meth:`Schedule.time_steps`).
Even passes go to half film a, odd ones to half film b.  Every seed here is a
function of the render's seed and the pass, step and chunk indices only.
"""

from __future__ import annotations

import math

import mitsuba as mi
import numpy as np

from ..arrays import jit_array
from ..film import Film
from ..job import RenderSettings
from ..observers import Observer
from .timing import TimeStep, pass_times, steps_per_pass, time_steps
from .wavefront import (
    FilmStrata,
    chunk_seed,
    exact_sampler,
    largest_exact_count,
    make_sampler,
)

#: Samples per pixel of one pass in time-budget mode (the first two passes;
#: then as many as fit in 1 / PASSES_PER_BUDGET of the budget, up to MAX_PASS_SPP).
#: Mitsuba's samplers stratify a pixel's samples within a pass only, and each
#: pass has a fixed cost: a few large passes beat many small ones.
TIME_MODE_PASS_SPP = 4
#: Time mode's first passes trace at most this many paths (all views' pixels
#: x spp, at least 1 spp): their cost is not known yet, and a pass is not cut
#: (100 views at 256 x 256 took 268 s for one pass of 4 spp against a 30 s budget).
FIRST_PASS_PATHS = 1 << 22
#: There a multi-view path of K views counts as 1 + MULTIVIEW_PATH_COST (K - 1)
#: paths, about what it costs against an independent one (grid:4x4 1.4-3.1,
#: hemisphere:100 9-13), so that its first passes fit the budget as well.
MULTIVIEW_PATH_COST = 0.1
PASSES_PER_BUDGET = 4
MAX_PASS_SPP = 256
#: Motion time steps: each traced pixel takes s native samples at the step's
#: time, s the smallest count that gives a step MIN_STEP_LANES lanes on average
#: (every step has a fixed cost of tracing and launching before its first path),
#: at most MAX_SAMPLES_PER_STEP and at most half the pass's spp (>= 2 distinct
#: times per pass in every shutter).
MIN_STEP_LANES = 1 << 16
MAX_SAMPLES_PER_STEP = 8
#: Chunk index of the per-pass seed of the motion film strata (not a chunk's).
FILM_STRATA_SEED = 0x2C1B3C6D
#: Chunk index of the per-half seed of the static passes' film sequences.
FILM_SEQUENCE_SEED = 0x68E31DA4
#: Chunk index of the per-pass seed of the shared vertex's patterns (view_patterns).
VIEW_PATTERN_SEED = 0x3C6EF372


#: Time mode sizes passes so that their fixed cost (tracing the kernels:
#: a tenth of a second to a second a launch on scenes of many BSDFs) is at
#: most this share of a pass.
FIXED_COST_SHARE = 0.1


def seconds_per_spp(pass_spps: list[int], pass_seconds: list[float]) -> float:
    """Time mode's speed estimate: the seconds per spp of all passes but the
    first (it compiles the kernels), or of the first alone.  All of them, not
    the latest alone: single passes' times vary too much to size the next."""
    first = 1 if len(pass_spps) > 1 else 0
    return sum(pass_seconds[first:]) / sum(pass_spps[first:])


def pass_cost(pass_spps: list[int], pass_seconds: list[float]) -> tuple[float, float]:
    """(a, b) of the model t = a + b n of a pass of n spp: the least-squares
    fit over the passes but the first (it compiles), a the fixed seconds a
    pass pays whatever its size (tracing and launching its kernels, the side
    estimators' set-up), b the seconds per spp.  Where the sizes do not
    differ yet, or the fit is not a cost (a < 0 or b <= 0), a = 0 and b =
    :func:`seconds_per_spp`."""
    first = 1 if len(pass_spps) > 1 else 0
    n = [float(x) for x in pass_spps[first:]]
    t = list(pass_seconds[first:])
    flat = (0.0, seconds_per_spp(pass_spps, pass_seconds))
    if len(set(n)) < 2:
        return flat
    mean_n, mean_t = sum(n) / len(n), sum(t) / len(t)
    var = sum((x - mean_n) ** 2 for x in n)
    b = sum((x - mean_n) * (y - mean_t) for x, y in zip(n, t, strict=True)) / var
    a = mean_t - b * mean_n
    if b <= 0:
        return flat
    if a < 0:
        return 0.0, b
    return a, b


def samples_per_step(traced_pixels: int, spp: int) -> int:
    """s, the native samples per traced pixel of each time step of a pass of
    ``spp`` (``traced_pixels`` pixels traced a step on average): enough for
    MIN_STEP_LANES lanes a step, <= MAX_SAMPLES_PER_STEP, <= spp / 2.
    Unbiased for any s (the density D = s divides them)."""
    want = -(-MIN_STEP_LANES // max(1, int(traced_pixels)))
    return int(max(1, min(want, MAX_SAMPLES_PER_STEP, spp // 2)))


def first_pass_spp(pixels: int, path_cost: float = 1.0) -> int:
    """Time mode's first pass size: TIME_MODE_PASS_SPP, fewer where that many
    samples of every pixel of every view, each costing ``path_cost``
    independent paths, would be more than FIRST_PASS_PATHS."""
    paths = FIRST_PASS_PATHS // max(1, math.ceil(pixels * path_cost))
    return int(max(1, min(TIME_MODE_PASS_SPP, paths)))


def path_cost(settings: RenderSettings, observers: list[Observer]) -> float:
    """What one native path of the render costs, a priori, in independent paths."""
    if settings.shares_paths:
        return 1.0 + MULTIVIEW_PATH_COST * (len(observers) - 1)
    return 1.0


class Schedule:
    """The passes of one render: their spp, samplers, seeds, film sequences and time steps."""

    def __init__(self, settings: RenderSettings, observers: list[Observer], broken_time: bool):
        self.settings, self.observers, self.broken_time = settings, observers, broken_time
        self.timed = settings.time is not None
        self.adaptive = settings.adaptive
        spp = settings.spp
        if self.adaptive:
            spp = TIME_MODE_PASS_SPP
        elif self.timed:
            pixels = sum(o.pixel_count for o in observers)
            spp = first_pass_spp(pixels, path_cost(settings, observers))
        self.sampler = make_sampler(settings.sampler, spp)
        # Some samplers round the count (multijitter: 32 -> 35); use what they give.
        self.spp_pass = self.sampler.sample_count()
        #: spp mode: the spp of each pass (see configure); None: see pass_spp.
        self.plan: list[int] | None = None
        self.passes_wanted = 1
        if self.adaptive and not self.timed:
            self.passes_wanted = max(1, -(-settings.spp // self.spp_pass))

    def configure(
        self, motion: bool, independent_halves: bool, groups, traced_pixels: int | None
    ) -> None:
        """Plan the passes once motion and the halves are known.

        spp mode: one pass of ``spp``, or, with ``independent_halves`` (the
        control variate has work and needs two half films), two equal passes
        as large as the sampler stratifies exactly (<= spp / 2) and the
        remainder in the fewest exact passes: the total is exactly ``spp``
        (multijitter: 64 -> 30 + 30 + 4).  ``pass_spp``: no pass larger than it
        (pairs of equal passes, then the remainder).  Independent motion renders keep one
        pass: their time strata span it.  ``groups``: coincident observers
        (timing.coincidence_groups); ``traced_pixels``: pixels traced per
        time step on average (motion only).
        """
        s = self.settings
        self.motion, self.groups, self.traced_pixels = motion, groups, traced_pixels
        #: Independent halves for the control variate and the adaptive error
        #: estimate; otherwise one film sequence spans all the passes.
        self.independent_halves = independent_halves
        self.pass_samplers: dict[int, mi.Sampler] = {self.spp_pass: self.sampler}
        #: Time mode: the spp of the coming passes (grows after two, see grow).
        self.time_pass_spp = self.spp_pass
        capped = s.pass_spp is not None and s.pass_spp < s.spp
        if self.timed or self.adaptive or not (independent_halves or capped) or s.spp < 2:
            self.plan = None
            return
        # pass_spp: every pass at most that (exact: passes and total as said above).
        cap = s.pass_spp or s.spp
        plan = []
        if independent_halves:
            half = largest_exact_count(s.sampler, min(cap, s.spp // 2))
            plan = [half, half]
            while sum(plan) + 2 * half <= s.spp:
                plan += [half, half]
        while sum(plan) < s.spp:
            plan.append(largest_exact_count(s.sampler, min(cap, s.spp - sum(plan))))
        self.plan = plan
        self.passes_wanted = len(plan)

    # -- pass sizes --------------------------------------------------------------
    def pass_spp(self, pass_index: int) -> int:
        if self.plan is not None:
            return self.plan[pass_index]
        return self.time_pass_spp if self.timed and not self.adaptive else self.spp_pass

    def pass_sampler(self, spp: int) -> mi.Sampler:
        if spp not in self.pass_samplers:
            self.pass_samplers[spp] = exact_sampler(self.settings.sampler, spp)
        return self.pass_samplers[spp]

    def grow(self, passes_done: int, cost: tuple[float, float]) -> None:
        """Time mode: after two passes of TIME_MODE_PASS_SPP, one of twice that
        (two sizes: the fixed cost a of a pass and its cost b per spp can be
        told apart, :func:`pass_cost`), then passes as large as fit in 1 /
        PASSES_PER_BUDGET of the budget, or larger where the fixed cost would
        otherwise be more than FIXED_COST_SHARE of a pass (re-fitted after
        every pass; they never shrink; the last one is cut to the time left)."""
        if not self.timed or self.adaptive or passes_done < 2:
            return
        if passes_done == 2:
            self.time_pass_spp = max(self.time_pass_spp, 2 * self.spp_pass)
            return
        a, b = cost
        b = max(b, 1e-9)
        in_budget = (self.settings.time / PASSES_PER_BUDGET - a) / b
        fixed_small = a * (1 - FIXED_COST_SHARE) / FIXED_COST_SHARE / b
        # (At most twice the last size: a fit of a few noisy passes can be far off.)
        fit = min(int(max(in_budget, fixed_small)), 2 * self.time_pass_spp, MAX_PASS_SPP)
        self.time_pass_spp = max(self.time_pass_spp, self.exact_time_pass(fit))

    def exact_time_pass(self, limit: int) -> int:
        """The largest time-mode pass spp <= limit that the pass's sampler
        stratifies exactly (motion passes use the independent sampler)."""
        return largest_exact_count("independent" if self.motion else self.settings.sampler, limit)

    def fit_time_pass(
        self, spp: int, seconds_left: float, cost: tuple[float, float], last=None
    ) -> int:
        """Time mode: the next pass's spp, cut to what fits in the time left (at
        the measured cost a + b n, with a 5 % margin), so that the budget is
        spent; where not even 1 spp fits, 1 if that pass would end nearer the
        budget than stopping now, else 0 (stop).  ``last``: (spp, seconds) of
        the last pass; b is at least what it paid per spp beyond a (the fit
        lags when the machine slows down).  The film points follow their
        sequence whatever the pass sizes."""
        a, b = cost
        if last is not None and last[0] > 0:
            b = max(b, (last[1] - a) / last[0])
        fit = int((0.95 * seconds_left - a) / max(b, 1e-9))
        if fit >= spp:
            return spp
        if fit < 1:
            # Not even 1 spp fits: one more pass where it ends nearer the budget
            # than stopping now does (a pass of 1 spp can be a third of it).
            return 1 if a + b < 2 * seconds_left else 0
        return self.exact_time_pass(fit)

    def next_spp(
        self, passes_done: int, seconds_left: float, last: tuple[int, float], cost, error
    ) -> int:
        """The spp of the next pass, 0 to stop: time mode fits it to the time
        left (``cost``: :func:`pass_cost`; ``last``: the last pass's spp and
        seconds); adaptive stops at the budget (the next pass would take about
        as long as the last) or at the target error."""
        if self.timed and not self.adaptive:
            return self.fit_time_pass(self.pass_spp(passes_done), seconds_left, cost, last)
        if self.timed:
            if last[1] > seconds_left:
                return 0
        elif passes_done >= self.passes_wanted:
            return 0
        target = self.settings.target_error
        if target is not None and error is not None and error <= target:
            return 0
        return self.pass_spp(passes_done)

    # -- seeds and film sequences ------------------------------------------------
    def chunk_seed(self, pass_index: int, step_index: int, chunk_index: int) -> int:
        return chunk_seed(self.settings.seed, pass_index, chunk_index + 7919 * step_index)

    def view_pattern_seed(self, pass_index: int) -> int:
        return chunk_seed(self.settings.seed, pass_index, VIEW_PATTERN_SEED)

    def film_sequence(self, pass_index: int) -> int:
        """The seed of the film-point sequence of a pass.

        With ``film_strata`` "shared" or "per-pixel" the film points of a pixel
        follow one sequence over all the passes of the render (a stratified
        sampler stratifies within a pass only: a light's border crossing a
        pixel would be sampled by chance across passes).  Where the halves
        must be independent (the control variate, the adaptive error estimate)
        each half draws a sequence of its own.  With "off", each pass starts a
        sequence of its own.  Motion passes keep one sequence per pass: there
        the film points are stratified over the pass's time steps.
        """
        if self.settings.film_strata == "off" or self.motion:
            return chunk_seed(self.settings.seed, pass_index, FILM_STRATA_SEED)
        half = pass_index % 2 if self.independent_halves else 0
        return chunk_seed(self.settings.seed, half, FILM_SEQUENCE_SEED)

    def film_sequence_start(self, film: Film, halves: tuple[Film, Film]) -> int:
        """The index in its sequence of a uniform pass's first film point: the
        samples already in its half film, or in both where one sequence spans
        the render."""
        return int(film.spp if self.independent_halves else sum(h.spp for h in halves))

    def uniform_strata(self, pass_index: int, film: Film, halves) -> tuple | None:
        """(sequence seed, first index, per pixel) of a uniform pass's film
        points (wavefront.native_samples); None: the sampler's."""
        if self.settings.film_strata == "off":
            return None
        per_pixel = self.settings.film_strata == "per-pixel"
        return self.film_sequence(pass_index), self.film_sequence_start(film, halves), per_pixel

    def map_strata(self, pass_index: int, first: np.ndarray, counts: np.ndarray):
        """Adaptive passes: each pixel's film points go on from ``first`` (its
        next index in its half's sequence); None with ``film_strata`` off."""
        if self.settings.film_strata == "off":
            return None
        per_pixel = self.settings.film_strata != "shared"
        # (jit_array copies: the caller's counters are updated in place.)
        bits = (int((first + counts).max()) - 1).bit_length()
        observers = jit_array(mi.UInt32, np.arange(len(self.observers)))
        seed = self.film_sequence(pass_index)
        return FilmStrata(seed, observers, jit_array(mi.UInt32, first), True, per_pixel, bits)

    def stats(self) -> dict:
        """Its entries in the stats: time mode's last pass size, motion's steps."""
        out = {}
        if self.timed and not self.adaptive:
            out["time_pass_spp"] = self.time_pass_spp
        if self.motion:
            out["time_steps_per_pass"] = self.time_steps_in(self.pass_spp(0))
            out["samples_per_time_step"] = self.samples_per_step(self.pass_spp(0))
        return out

    # -- motion ------------------------------------------------------------------
    def samples_per_step(self, spp: int) -> int:
        return samples_per_step(self.traced_pixels, spp)

    def time_steps_in(self, spp: int) -> int:
        """Time steps of a motion pass of ``spp`` samples per pixel."""
        return -(-steps_per_pass(self.observers, 1) * spp // self.samples_per_step(spp))

    def time_steps(self, pass_index: int, spp: int) -> list[TimeStep]:
        """The time steps of a motion pass, stratified within the pass and
        across the passes of its half film (golden-ratio offsets); the two
        halves draw their own shifts, so that they stay independent (the
        control variate needs that)."""
        seed = self.settings.seed
        rng = np.random.default_rng([seed, pass_index])
        n_steps = self.time_steps_in(spp)
        shifts = np.random.default_rng([seed, 7, pass_index % 2]).random(n_steps)
        unit_times = pass_times(pass_index // 2, shifts)
        return time_steps(
            self.observers, n_steps, rng, self.broken_time, spp, self.groups,
            self.samples_per_step(spp), unit_times,
        )  # fmt: skip

    def step_strata(
        self, sequence_seed: int, streams: np.ndarray, counters: np.ndarray, step: TimeStep
    ) -> FilmStrata:
        """A time step's film points, stratified over the pass's steps: each
        stream (observer, or group of coincident ones) counts up from
        ``counters``, which this advances by the step's samples."""
        first = counters[streams]
        stream_ids = jit_array(mi.UInt32, streams)
        bits = (int(first.max()) + int(step.spp) - 1).bit_length()
        first_ids = jit_array(mi.UInt32, first)
        strata = FilmStrata(sequence_seed, stream_ids, first_ids, False, True, bits)
        counters[streams[step.traced_host]] += np.uint32(step.spp)
        return strata
