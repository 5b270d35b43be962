"""Integrators: the shared path-extension loop and the two rendering methods.

:func:`render_job` runs passes of native samples over all observers, chunked
to bound memory, with either method, until the spp count or the time budget
is reached.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace

import drjit as dr
import mitsuba as mi
import numpy as np

from ..adaptive import PILOT_PASSES, SampleMap, relative_error
from ..camera import CameraArray
from ..errors import MvptError
from ..film import Film, combine_halves
from ..job import MultiviewSettings, RenderSettings
from ..observers import Observer
from ..progress import progress_bar
from ..sharing.materials import MaterialTable
from ..sharing.shift import Members
from . import fused, independent, multiview
from .context import Chunk, RenderContext
from .emitter_cv import emitter_bins
from .pathcore import PathSettings
from .seen_emission import SeenEmission
from .timing import (
    coincidence_groups,
    film_streams,
    needs_time,
    pass_times,
    steps_per_pass,
    time_steps,
    traced_pixels_per_step,
)
from .unshared import UnsharedPaths, unshared_pixels
from .view_patterns import ViewPatterns
from .wavefront import (
    FilmStrata,
    chunk_seed,
    chunks,
    exact_sampler,
    largest_exact_count,
    make_sampler,
    mapped_samples,
    native_samples,
)

#: Samples per pixel of one pass in time-budget mode (the first two passes;
#: then as many as fit in 1 / PASSES_PER_BUDGET of the budget, up to MAX_PASS_SPP).
#: Mitsuba's samplers stratify a pixel's samples within a pass only, and each
#: pass has a fixed cost: at 256x256, 60 s, one render each in turn, 1/4 against
#: 1/12 of the budget gave the independent method 945 spp instead of 726 and
#: 1.52x less MSE on cornell-box stereo:0.065, the multi-view method 1.38x less
#: on grid:3x3:0.05 (and 1.09x on stereo; independent on 3x3: 0.88x, a slow
#: pass there left it 10 % fewer spp).
TIME_MODE_PASS_SPP = 4
PASSES_PER_BUDGET = 4
MAX_PASS_SPP = 256
#: Motion time steps: each traced pixel takes s native samples at the step's
#: time, s the smallest count that gives a step MIN_STEP_LANES lanes on average
#: (every step costs 5-9 ms of tracing and launching before its first path;
#: paths cost about 0.5 us each on 2 cores), at most MAX_SAMPLES_PER_STEP and at
#: most half the pass's spp (>= 2 distinct times per pass in every shutter).
#: cornell-moving-cubes, frames:8:24:2 at 128x128, 8 s, 2 repetitions: the
#: independent method's MSE was 6.5e-4 with s = 1, 4.8e-4 with s = 2 and 4; the
#: merged multi-view method (half the lanes a step) gains more.
MIN_STEP_LANES = 1 << 16
MAX_SAMPLES_PER_STEP = 8
#: Chunk index of the per-pass seed of the motion film strata (not a chunk's).
FILM_STRATA_SEED = 0x2C1B3C6D
#: Chunk index of the per-half seed of the static passes' film sequences.
FILM_SEQUENCE_SEED = 0x68E31DA4
#: Chunk index of the per-pass seed of the shared vertex's patterns (view_patterns).
VIEW_PATTERN_SEED = 0x3C6EF372


def render_job(
    scene: mi.Scene,
    observers: list[Observer],
    settings: RenderSettings,
    progress: bool = False,
    path: PathSettings | None = None,
    broken_density: bool = False,
    animation=None,
    broken_time: bool = False,
) -> tuple[dict, dict]:
    """Render all observers; returns (images by name, stats).

    Passes: one pass of ``settings.spp`` (fixed spp; two large ones where the
    weight-sum control variate needs both half films: multi-view, tent), or,
    until ``settings.time`` is spent, two passes of TIME_MODE_PASS_SPP and then
    passes as large as fit in 1 / PASSES_PER_BUDGET of the budget; with
    ``settings.adaptive`` passes of TIME_MODE_PASS_SPP samples per pixel on
    average, the first two uniform and the others from the sample map
    (mvpt.adaptive), until the spp budget, the time or the target error.

    Motion (``animation`` moves geometry, or the shutters differ): every pass
    is a sequence of time steps (mvpt.integrators.timing); the geometry is set
    to each step's time and put back as loaded when rendering ends.

    ``path``, ``broken_density`` and ``broken_time`` build deliberately broken
    estimators for tests (uniform densities in the weights whatever the map;
    sharing with observers whose shutter is closed).
    """
    renderer = Renderer(scene, observers, settings, path, broken_density, broken_time)
    with _bound(animation, scene) as bound:
        renderer.set_motion(bound)
        renderer.run(progress)
    return renderer.finish()


@contextmanager
def _bound(animation, scene: mi.Scene):
    """The animation bound to the scene (None where nothing moves), the scene
    put back as loaded on leaving."""
    bound = animation.bind(scene) if animation is not None and not animation.is_static else None
    try:
        yield bound
    finally:
        if bound is not None:
            bound.restore()


def render_interleaved(
    scene: mi.Scene,
    observers: list[Observer],
    settings: list[RenderSettings],
    animation=None,
    progress: bool = False,
) -> list[tuple[dict, dict]]:
    """Render several jobs of one scene and rig in turn, one pass of each at a
    time, until every one has finished; returns (images, stats) per job.

    For comparisons at equal time on a machine whose speed drifts: every job
    runs under the same load, and each counts only its own time against its
    budget (:meth:`Renderer.passes`).  ``stats["seconds"]`` is that time, with
    the finishing (image formation) included.  (Rendered one after the other,
    the independent method reached 724 spp on cornell-box stereo:0.065 in 60 s
    in one run and 996 in another, an hour apart.)  ``progress``: one bar for
    all the jobs (of their summed budgets where all are timed).
    """
    # One binding for all: each pass poses the geometry at its own step times.
    # (With a second live binding of the same scene, the second job's images
    # differed from the same job rendered alone.)
    with _bound(animation, scene) as bound:
        renderers = []
        for s in settings:
            renderer = Renderer(scene, observers, s, None, False, False)
            renderer.set_motion(bound)
            renderers.append(renderer)
        running = [r.passes() for r in renderers]
        geometry_seconds = [0.0] * len(renderers)
        timed = all(s.time is not None for s in settings)
        with progress_bar(progress) as bar:
            task = None
            if bar is not None:
                total = sum(s.time for s in settings) if timed else None
                task = bar.add_task(f"{len(settings)} renders in turn", total=total)
            while any(p is not None for p in running):
                for i, p in enumerate(running):
                    if p is None:
                        continue
                    before = bound.seconds_spent() if bound is not None else 0.0
                    if next(p, None) is None:
                        running[i] = None
                    if bound is not None:
                        geometry_seconds[i] += bound.seconds_spent() - before
                    if bar is not None:
                        bar.update(task, completed=sum(r.seconds for r in renderers))
            if bar is not None and timed:  # the last passes are cut to what is left
                bar.update(task, completed=total)
        results = []
        for r, geometry in zip(renderers, geometry_seconds, strict=True):
            t0 = time.perf_counter()
            images, stats = r.finish()
            stats["seconds"] = r.seconds + time.perf_counter() - t0
            if bound is not None:
                stats["seconds_setting_geometry"] = geometry
            results.append((images, stats))
    return results


class Renderer:
    """Passes of native samples over all observers, with either method."""

    def __init__(self, scene, observers, settings, path, broken_density, broken_time):
        if settings.adaptive and any(o.pixel_filter != "box" for o in observers):
            raise MvptError(
                "adaptive sampling with the tent filter is not available yet; use the box filter",
                key="pixel_filter",
            )
        self.scene, self.observers, self.settings = scene, observers, settings
        self.cameras = CameraArray(observers)
        self.halves: tuple[Film, Film] | None = None
        #: The path settings as given; set_motion decides who estimates the
        #: emission seen directly (self.path: the ones the passes use).
        self.path_given = path or PathSettings(
            max_depth=settings.max_depth, rr_depth=settings.rr_depth
        )
        self.broken_density, self.broken_time = broken_density, broken_time
        self.stats: dict = {"passes": 0}
        #: Seconds spent rendering passes so far (what a time budget counts).
        self.seconds = 0.0
        self.timed = settings.time is not None
        self.adaptive = settings.adaptive
        spp = TIME_MODE_PASS_SPP if (self.timed or self.adaptive) else settings.spp
        self.sampler = make_sampler(settings.sampler, spp)
        # Some samplers round the count (multijitter: 32 -> 35); use what they give.
        self.spp_pass = self.sampler.sample_count()
        #: spp mode: the spp of each pass (see plan_passes); None: see pass_spp.
        self.plan: list[int] | None = None
        self.passes_wanted = 1
        if self.adaptive and not self.timed:
            self.passes_wanted = max(1, -(-settings.spp // self.spp_pass))
        self.max_lanes = settings.wavefront_size
        #: Motion passes: coincident observers as one technique (multi-view only).
        self.groups = None
        if settings.method == "multiview":
            self.options = MultiviewSettings.from_dict(settings.multiview)
            if self.options.merge_coincident and self.options.share:
                self.groups = coincidence_groups(observers)
            self.materials = MaterialTable(scene)
            #: Static passes share among every observer.
            self.all_members = Members.of(np.ones(len(observers), dtype=bool))
            # P prefixes expand to P * K pair lanes: bound those.  (Fused chunks
            # store no pair lanes, but whole wavefronts were no faster there:
            # grid:5x5, 256x256, 4 spp, 11.7-11.9 s a render, 10.8-12.4 s so.)
            self.max_lanes = max(self.spp_pass, settings.wavefront_size // len(observers))
        #: Motion passes: each observer's film-point stream (timing.film_streams).
        self.film_streams = film_streams(observers, self.groups)
        self.sample_map = SampleMap(self.cameras)
        self.errors: list[float] = []
        #: Wall time of the adaptive sampler itself (error estimates, maps).
        self.sampler_seconds = 0.0
        self.pixels_per_view = np.array([o.pixel_count for o in observers])
        # Adaptive and motion passes have varying counts per pixel: the
        # independent sampler fits them (Mitsuba's stratified samplers do not).
        self.map_sampler = make_sampler("independent", 1)
        #: Adaptive passes: the next film-sequence index of each pixel, per half.
        pixels = self.cameras.pixel_total
        self.pixel_counters = [np.zeros(pixels, dtype=np.uint32) for _ in range(2)]
        self.seen: SeenEmission | None = None
        #: Multi-view: the extra paths of the unshared pixels (None: off or
        #: none; False: not built yet).
        self.unshared: UnsharedPaths | None | bool = False
        self.set_motion(None)

    def set_motion(self, bound) -> None:
        self.bound = bound
        self.motion = needs_time(self.observers, bound is not None)
        s = self.settings
        #: The emission seen directly, estimated on its own (static, uniform
        #: passes only: mvpt.integrators.seen_emission); None: by the paths.
        #: Built once (its edge pixels trace rays), whatever the calls here.
        if not (s.seen_emission > 0 and not self.motion and not self.adaptive):
            self.seen = None
        elif self.seen is None:
            self.seen = SeenEmission(
                self.scene, self.cameras, s.seen_emission, s.seed, s.wavefront_size
            )
        self.path = replace(self.path_given, emission_seen_directly=self.seen is None)
        self.set_unshared()
        #: The control variate: as asked, or by default where the two half
        #: films are independent anyway (adaptive: its error estimate; motion:
        #: a film sequence per pass).  See :data:`mvpt.job.RenderSettings`.
        self.control_variate = (
            s.control_variate if s.control_variate is not None else self.adaptive or self.motion
        )
        self.make_films()
        if self.motion:
            self.traced_pixels_per_step = traced_pixels_per_step(
                self.observers, self.groups, self.pixels_per_view
            )
        if self.motion and self.adaptive:
            raise MvptError(
                "adaptive sampling of animations or of differing shutters is not available yet",
                key="adaptive",
            )
        self.plan_passes()

    def set_unshared(self) -> None:
        """The extra paths of the pixels the multi-view method cannot share
        (static, uniform passes; mvpt.integrators.unshared), built once."""
        s = self.settings
        wanted = s.method == "multiview" and not self.motion and not self.adaptive
        if wanted:
            wanted = self.options.unshared_paths and self.options.share and len(self.observers) > 1
        if not wanted:
            self.unshared = None
        elif self.unshared is False:
            pixels = unshared_pixels(
                self.scene, self.cameras, self.materials, self.options.unshared_alpha
            )
            self.unshared = None
            if pixels.any():
                self.unshared = UnsharedPaths(
                    self.scene, self.cameras, pixels, s.seed, s.wavefront_size
                )

    def make_films(self) -> None:
        """Even and odd passes go to two half films: their difference is the
        error estimate, and each one's radiance is the other's control variate.
        Sub-pixel bins where samples are shifted between different cameras
        (the multi-view method, but for the frames of one still camera, which
        are merged) and the control variate is on: their splats land anywhere
        in a pixel.  Without it, one bin: splats into a 4x smaller film
        (grid:3x3:0.05, 256x256, 24 spp: splat stage 2.1 -> 1.4 s of 14 s; the
        emitter control variate then works per pixel, the same MSE).  The independent
        method's box weight sums are exact per pixel and its splats stay as
        cheap as they were (the bins cost it 9 % against Mitsuba's path, 9
        views at 256x256); merged frames get one sample per pixel and step, at
        points stratified over the pass (frames:8:24:2, 128x128, 12 s, 3
        repetitions: MSE 1.2e-4 with one bin, 1.4e-4 with four)."""
        shifted = self.settings.method == "multiview" and self.control_variate
        if shifted and self.motion and self.groups is not None:
            shifted = len(set(self.groups.tolist())) > 1
        # The weight sums C serve the control variates (and their tests' weight-sum
        # check); with the emission seen directly on its own neither runs, and
        # the splats skip a fourth of their scatters.
        weights = self.control_variate or self.seen is None
        layout = (shifted, weights)
        if self.halves is None or self.film_layout != layout:
            self.halves = tuple(Film(self.cameras, shifted, weights) for _ in range(2))
            self.film_layout = layout

    def plan_passes(self) -> None:
        """spp mode: one pass of ``spp``, or, where the control variate has work
        to do and needs two half films, two equal passes as large as the sampler
        stratifies exactly (<= spp / 2) and the remainder in the fewest exact
        passes: the total is exactly ``spp`` (multijitter: 64 -> 30 + 30 + 4).
        It has work where the weight sums vary: the multi-view method (static
        or moving) and the tent filter.  Independent motion renders keep one
        pass: their time strata span it, and four passes of a quarter of the
        strata each doubled the standard error of the motion-blur test."""
        s = self.settings
        self.pass_samplers: dict[int, mi.Sampler] = {self.spp_pass: self.sampler}
        #: Time mode: the spp of the coming passes (grows after two, see run).
        self.time_pass_spp = self.spp_pass
        #: Whether pixels' weight sums vary (the control variates have work):
        #: shifted samples, or the tent filter's splats in a static scene.
        self.weights_vary = s.method == "multiview" or (self.cameras.any_tent and not self.motion)
        #: Independent halves for the control variate and the adaptive error
        #: estimate; otherwise one film sequence spans all the passes.
        self.independent_halves = self.adaptive or (self.control_variate and self.weights_vary)
        if self.timed or self.adaptive or not self.independent_halves or s.spp < 2:
            self.plan = None
            return
        half = largest_exact_count(s.sampler, s.spp // 2)
        plan = [half, half]
        while sum(plan) < s.spp:
            plan.append(largest_exact_count(s.sampler, s.spp - sum(plan)))
        self.plan = plan
        self.passes_wanted = len(plan)

    def grow_time_passes(self, seconds_per_spp: float) -> None:
        """Time mode: after two passes of TIME_MODE_PASS_SPP, make the coming
        passes as large as fit in 1 / PASSES_PER_BUDGET of the budget at the
        speed measured so far (re-fitted after every pass; they never shrink).
        Stratified samplers stratify within a pass: 16-spp passes of multijitter
        gave 2.5x (independent) and 3x (multi-view) less variance per sample than
        4-spp passes (cornell-box grid:3x3:0.05, 128x128)."""
        fit = int(self.settings.time / PASSES_PER_BUDGET / max(seconds_per_spp, 1e-9))
        fit = min(fit, MAX_PASS_SPP)
        self.time_pass_spp = max(self.time_pass_spp, self.exact_time_pass(fit))

    def exact_time_pass(self, limit: int) -> int:
        """The largest time-mode pass spp <= limit that the pass's sampler
        stratifies exactly (motion passes use the independent sampler)."""
        return largest_exact_count("independent" if self.motion else self.settings.sampler, limit)

    def fit_time_pass(self, spp: int, seconds_left: float, seconds_per_spp: float) -> int:
        """Time mode: the next pass's spp, cut to what fits in the time left (at
        the last pass's speed, with a 5 % margin); 0 where not even 1 spp fits.
        (Stopping once a whole pass no longer fitted left up to a pass unused:
        grid:5x5:0.05 at 256x256, 60 s, spent 50 s.)  The film points follow
        their sequence whatever the pass sizes."""
        fit = int(0.95 * seconds_left / max(seconds_per_spp, 1e-9))
        if fit >= spp:
            return spp
        if fit < 1:
            return 0
        return self.exact_time_pass(fit)

    def pass_spp(self, pass_index: int) -> int:
        if self.plan is not None:
            return self.plan[pass_index]
        return self.time_pass_spp if self.timed and not self.adaptive else self.spp_pass

    def samples_per_step(self, spp: int) -> int:
        """s, the native samples per traced pixel of each time step of a pass of
        ``spp``: enough for MIN_STEP_LANES lanes a step, <= MAX_SAMPLES_PER_STEP,
        <= spp / 2.  Unbiased for any s (the density D = s divides them)."""
        want = -(-MIN_STEP_LANES // max(1, int(self.traced_pixels_per_step)))
        return int(max(1, min(want, MAX_SAMPLES_PER_STEP, spp // 2)))

    def time_steps_in(self, spp: int) -> int:
        """Time steps of a motion pass of ``spp`` samples per pixel."""
        return -(-steps_per_pass(self.observers, 1) * spp // self.samples_per_step(spp))

    def pass_sampler(self, spp: int) -> mi.Sampler:
        if spp not in self.pass_samplers:
            self.pass_samplers[spp] = exact_sampler(self.settings.sampler, spp)
        return self.pass_samplers[spp]

    # -- the pass loop ----------------------------------------------------------
    def run(self, progress: bool) -> None:
        for _ in self.passes(progress):
            pass

    def passes(self, progress: bool = False) -> Iterator[int]:
        """Render pass after pass; yields the number of passes done after each.

        The time budget counts only the time spent in here (``self.seconds``),
        not the time between a yield and the next resumption, so that
        renderers driven in turn, pass by pass (:func:`render_interleaved`),
        each get their whole budget under the same machine load.
        """
        settings = self.settings
        budget = settings.time or 0.0
        resumed = time.perf_counter()

        def elapsed() -> float:
            return self.seconds + time.perf_counter() - resumed

        with progress_bar(progress) as bar:
            task = None
            if bar is not None:
                total = budget if self.timed else self.passes_wanted
                task = bar.add_task(f"{settings.method} [{len(self.observers)} views]", total=total)
            pass_index = 0
            spp = self.pass_spp(0)
            pass_spps = self.stats["pass_spp"] = []
            pass_seconds = []
            while True:
                t_pass = time.perf_counter()
                self.render_pass(pass_index, spp)
                pass_spps.append(spp)
                pass_seconds.append(time.perf_counter() - t_pass)
                pass_index += 1
                self.stats["passes"] = pass_index
                last_pass = pass_seconds[-1]
                seconds_per_spp = self.seconds_per_spp(pass_spps, pass_seconds)
                if self.timed and not self.adaptive and pass_index >= 2:
                    self.grow_time_passes(seconds_per_spp)
                error = None
                if self.adaptive and pass_index >= PILOT_PASSES:
                    t_err = time.perf_counter()
                    error = float(np.mean(self.relative_error()))
                    self.errors.append(error)
                    self.sampler_seconds += time.perf_counter() - t_err
                if bar is not None:
                    spp_now = self.sample_map.total.sum() / self.cameras.pixel_total
                    text = f"{spp_now:.0f} spp" + (f", rel. error {error:.4f}" if error else "")
                    done = min(elapsed(), budget) if self.timed else pass_index
                    bar.update(task, completed=done, description=text)
                self.seconds += time.perf_counter() - resumed
                yield pass_index
                resumed = time.perf_counter()
                if self.timed and not self.adaptive:
                    spp = self.fit_time_pass(
                        self.pass_spp(pass_index), budget - elapsed(), seconds_per_spp
                    )
                    if spp == 0:
                        break
                    continue
                if self.timed:
                    if elapsed() + last_pass > budget:
                        break
                elif pass_index >= self.passes_wanted:
                    break
                if settings.target_error is not None and error is not None:
                    if error <= settings.target_error:
                        break
                spp = self.pass_spp(pass_index)
        self.seconds += time.perf_counter() - resumed

    @staticmethod
    def seconds_per_spp(pass_spps: list[int], pass_seconds: list[float]) -> float:
        """Time mode's speed estimate: the seconds per spp of all passes but the
        first (it compiles the kernels), or of the first alone.  (The second
        pass's time alone sized every later pass: identical 4-spp motion passes
        took 0.5 to 1.7 s, and after a slow one a render kept 4-spp passes with
        their fixed cost: 112 spp in one render, 73 in the next.)"""
        first = 1 if len(pass_spps) > 1 else 0
        return sum(pass_seconds[first:]) / sum(pass_spps[first:])

    def relative_error(self) -> np.ndarray:
        a, b = self.halves
        return relative_error(a.images(), b.images(), self.cameras)

    def render_pass(self, pass_index: int, spp: int) -> None:
        """One pass: uniform, from the sample map, or a sequence of time steps."""
        film = self.halves[pass_index % 2]
        mapped = self.adaptive and pass_index >= PILOT_PASSES
        if mapped:
            t_map = time.perf_counter()
            self.sample_map.set_from_error(self.relative_error(), self.spp_pass)
            self.sampler_seconds += time.perf_counter() - t_map
        if self.motion:
            rng = np.random.default_rng([self.settings.seed, pass_index])
            n_steps = self.time_steps_in(spp)
            # Stratified within the pass, and across the passes of its half film
            # (golden-ratio offsets); the two halves draw their own shifts, so
            # that they stay independent (the control variate needs that).
            half = pass_index % 2
            shifts = np.random.default_rng([self.settings.seed, 7, half]).random(n_steps)
            unit_times = pass_times(pass_index // 2, shifts)
            steps = time_steps(
                self.observers, n_steps, rng, self.broken_time, spp, self.groups,
                self.samples_per_step(spp), unit_times,
            )  # fmt: skip
        else:
            steps = [None]
        # Motion: each stream's film points count up over the pass's time steps
        # (stream: the observer, or its group of coincident observers).
        streams = self.film_streams
        counters = np.zeros(len(self.observers), dtype=np.uint32)
        sequence_seed = self.film_sequence(pass_index)
        per_pixel = self.settings.film_strata != "shared" or self.motion
        for step_index, step in enumerate(steps):
            if step is not None:
                if self.bound is not None:
                    self.bound.set_time(step.t)
                # step.spp native samples per pixel of every traced (open) observer.
                traced_pixels = np.repeat(step.traced_host, self.pixels_per_view)
                self.sample_map.counts = traced_pixels.astype(np.uint32) * np.uint32(step.spp)
            elif not mapped:
                self.sample_map.set_uniform(spp)
            self.sample_map.record()
            seed_base = (pass_index, step_index)
            if mapped or step is not None:
                strata = None
                if step is not None:  # film points stratified over the pass's steps
                    first = counters[streams]
                    stream_ids = mi.UInt32(streams.astype(np.uint32))
                    bits = (int(first.max()) + int(step.spp) - 1).bit_length()
                    strata = FilmStrata(
                        sequence_seed, stream_ids, mi.UInt32(first), False, per_pixel, bits
                    )
                    counters[streams[step.traced_host]] += np.uint32(step.spp)
                elif self.settings.film_strata != "off":  # adaptive: per pixel
                    # A copy: mi.UInt32 of a NumPy array shares its memory on
                    # the LLVM backend, and the counters are updated in place.
                    first = self.pixel_counters[pass_index % 2].copy()
                    bits = (int((first + self.sample_map.counts).max()) - 1).bit_length()
                    observers = mi.UInt32(np.arange(len(self.observers), dtype=np.uint32))
                    strata = FilmStrata(
                        sequence_seed, observers, mi.UInt32(first), True, per_pixel, bits
                    )
                self.render_mapped(film, seed_base, step, mapped, strata)
            else:
                t_paths = time.perf_counter()
                self.render_uniform(film, seed_base, self.pass_sampler(spp), spp, pass_index)
                path_seconds = time.perf_counter() - t_paths if self.timed else None
                if self.unshared is not None:
                    self.unshared.render_pass(spp, self.path, path_seconds)
                if self.seen is not None:
                    self.seen.render_pass(spp, path_seconds)
            if self.adaptive:  # each pixel's next film-sequence index in this half
                self.pixel_counters[pass_index % 2] += self.sample_map.counts.astype(np.uint32)
        film.add_samples(spp)

    def film_sequence(self, pass_index: int) -> int:
        """The seed of the film-point sequence of a pass.

        With ``film_strata`` "shared" or "per-pixel" the film points of a pixel
        follow one sequence over all the passes of the render (a stratified
        sampler stratifies within a pass only: with passes of 4-16 spp, a
        light's border crossing a pixel was sampled by chance across passes).
        Where the halves must be independent (the control variate, the
        adaptive error estimate) each half draws a sequence of its own; two
        sequences of n / 2 cover a light's border worse than one of n
        (cornell-box grid:3x3:0.05, 256x256, 60 s, multi-view: MSE 1.02e-5
        with one sequence and no control variate, 1.78e-5 with two and the
        control variate; border pixels 1.6e-6 against 1.04e-5).  With "off",
        each pass starts a sequence of its own.

        Motion passes keep one sequence per pass, one pattern per pixel: there
        the film points are stratified over the pass's time steps, and
        continuing them over passes with a shared pattern was worse
        (cornell-moving-cubes frames:8:24:4, 128x128, 12 s, multi-view: MSE
        9.4e-5 against 6.6e-5).
        """
        if self.settings.film_strata == "off" or self.motion:
            return chunk_seed(self.settings.seed, pass_index, FILM_STRATA_SEED)
        half = pass_index % 2 if self.independent_halves else 0
        return chunk_seed(self.settings.seed, half, FILM_SEQUENCE_SEED)

    def film_sequence_start(self, film: Film) -> int:
        """The index in its sequence of a uniform pass's first film point: the
        samples already in its half film, or in both where one sequence spans
        the render."""
        return int(film.spp if self.independent_halves else sum(h.spp for h in self.halves))

    def render_uniform(
        self, film: Film, seed_base, sampler: mi.Sampler, spp: int, pass_index: int
    ) -> None:
        """spp samples in every pixel, stratified by the configured sampler; the
        film points stratified over all the passes of the half film (one
        sequence per half: the halves stay independent)."""
        total = self.cameras.pixel_total * spp
        strata = None
        if self.settings.film_strata != "off":
            per_pixel = self.settings.film_strata == "per-pixel"
            strata = (self.film_sequence(pass_index), self.film_sequence_start(film), per_pixel)
        vertex_strata = strata is not None and self.settings.vertex_strata
        patterns = None
        if self.settings.method == "multiview" and self.options.view_patterns:
            pattern_seed = chunk_seed(self.settings.seed, pass_index, VIEW_PATTERN_SEED)
            patterns = ViewPatterns(pattern_seed, spp, len(self.observers))
        for ci, (start, count) in enumerate(chunks(total, spp, self.max_lanes)):
            seed = self.seed(seed_base, ci)
            samples = native_samples(
                self.cameras, sampler, spp, start, count, seed, strata, vertex_strata
            )
            self.render_chunk(film, sampler, samples, seed, None, None, patterns)

    def render_mapped(self, film: Film, seed_base, step, mapped: bool, strata=None) -> None:
        """sample_map.counts samples per pixel (adaptive map or the open observers);
        ``strata``: see :func:`~mvpt.integrators.wavefront.mapped_samples`."""
        counts = self.sample_map.counts
        cumulative = mi.UInt32(np.concatenate([[0], np.cumsum(counts)[:-1]]))
        # D = n(p) / n_ref: the native density each estimator divides by.
        n_ref = self.spp_pass if mapped else 1
        density_host = counts.astype(np.float32) / np.float32(n_ref)
        if self.broken_density:
            density_host = np.ones_like(density_host)
        density = mi.Float(np.maximum(density_host, 1e-30))
        for ci, (start, count) in enumerate(chunks(self.sample_map.lanes, 1, self.max_lanes)):
            seed = self.seed(seed_base, ci)
            samples = mapped_samples(
                self.cameras, self.map_sampler, cumulative, density, start, count, seed, strata
            )
            self.render_chunk(
                film, self.map_sampler, samples, seed, density if mapped else None, step
            )

    def seed(self, seed_base, chunk_index: int) -> int:
        pass_index, step_index = seed_base
        return chunk_seed(self.settings.seed, pass_index, chunk_index + 7919 * step_index)

    def render_chunk(self, film, sampler, samples, seed, density_map, step, patterns=None) -> None:
        # A time at which one observer (or one group of coincident ones) is open
        # has nobody to shift to: the multi-view method is then path tracing, at
        # its cost, splatted into the group's open members.
        alone = step is not None and int(step.shares_host.sum()) <= 1 and not self.broken_time
        if self.settings.method == "multiview" and alone:
            for key in (*multiview.STAT_KEYS, "shared_outside_shutter"):
                self.stats.setdefault(key, 0)
            self.stats.setdefault("seconds_split", dict.fromkeys(multiview.TIME_KEYS, 0.0))
            receivers = 1
            if step.receiver_count_host is not None:
                receivers = int(step.receiver_count_host[step.traced_host].sum())
            self.stats["contributions"] += samples.count * receivers
        if self.settings.method == "multiview" and not alone:
            members = self.all_members if step is None else Members.of(step.shares_host)
            fuse = fused.fits(self.options, self.materials, members.count)
            ctx = RenderContext(
                self.scene, self.cameras, self.path, self.stats, self.options, self.materials
            )
            chunk = Chunk(
                film, sampler, samples, seed ^ 0x5BD1E995, density_map, step, members, patterns
            )
            (fused if fuse else multiview).render_chunk(ctx, chunk)
        else:
            ctx = RenderContext(self.scene, self.cameras, self.path, self.stats)
            independent.render_chunk(ctx, Chunk(film, sampler, samples, seed, step=step))
        # Kernel launches are asynchronous: wait, so that time budgets and the
        # progress bar measure finished work.
        dr.sync_thread()

    # -- results ----------------------------------------------------------------
    def fixed_beta(self):
        """The emitter control variate's beta where the halves' one is off and
        the weight sums vary (mvpt.integrators.emitter_cv); static scenes only
        (a moving light has no one Le per bin)."""
        off = self.control_variate or not self.settings.emitter_control_variate
        # (Where the emission seen directly has its own estimate, the paths'
        # images hold none of it: nothing for beta = Le to cancel.)
        if off or self.motion or not self.weights_vary or self.seen is not None:
            return None
        return emitter_bins(self.scene, self.cameras, self.halves[0].bins)

    def finish(self) -> tuple[dict, dict]:
        stats = self.stats
        images, stats["control_variate"], stats["_weight_sums"] = combine_halves(
            *self.halves, self.control_variate, self.fixed_beta()
        )
        stats["nonfinite_samples"] = sum(h.nonfinite_count() for h in self.halves)
        if self.unshared is not None:
            images = self.unshared.combine(images, sum(h.spp for h in self.halves))
            stats["unshared_paths"] = self.unshared.summary()
            stats["nonfinite_samples"] += self.unshared.film.nonfinite_count()
        if self.seen is not None:
            for name, image in self.seen.images().items():
                images[name] = images[name] + image
            stats["seen_emission"] = self.seen.stats()
            stats["nonfinite_samples"] += self.seen.film.nonfinite_count()
        if self.bound is not None:
            stats["seconds_setting_geometry"] = self.bound.seconds_spent()
        if self.timed and not self.adaptive:
            stats["time_pass_spp"] = self.time_pass_spp
        if self.motion:
            stats["time_steps_per_pass"] = self.time_steps_in(self.pass_spp(0))
            stats["samples_per_time_step"] = self.samples_per_step(self.pass_spp(0))
        if "contributions" in stats:
            stats["contributions_per_path"] = stats["contributions"] / max(stats["paths"], 1)
        per_view_spp = self.sample_map.per_observer(self.sample_map.total)
        stats["spp"] = {o.name: float(per_view_spp[o.name].mean()) for o in self.observers}
        if self.adaptive:
            stats["adaptive_sampling"] = {
                "errors_per_pass": self.errors,
                "pilot_passes": PILOT_PASSES,
                "sampler_seconds": self.sampler_seconds,
            }
            stats["_maps"] = {
                "samples": per_view_spp,
                "error": self.sample_map.per_observer(self.relative_error().astype(np.float32)),
            }
        return images, stats
