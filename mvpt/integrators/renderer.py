"""The Renderer: passes of native samples over all observers, with any method.

Prepare (the method, the pass schedule, the half films, the side
estimators), render pass after pass (uniform, from the adaptive sample map,
or a sequence of motion time steps, each in chunks the method renders),
finish (the half films combined, the side estimators folded in, the stats).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace

import drjit as dr
import mitsuba as mi
import numpy as np

from ..adaptive import PILOT_PASSES, AdaptiveSampler, SampleMap
from ..arrays import exclusive_sums, jit_array
from ..camera import CameraArray
from ..errors import MvptError
from ..film import Film, combine_halves
from ..job import RenderSettings
from ..kernels import flush as flush_kernel_log
from ..kernels import kernel_log
from ..observers import Observer
from ..progress import progress_bar
from ..settings import AOVS
from . import frozen
from .aovs import render_aovs
from .choice import ShareChoice, chosen_renderer
from .context import Chunk
from .emitter_cv import emitter_bins
from .methods import METHODS
from .pathcore import PathSettings
from .schedule import Schedule, pass_cost
from .seen_emission import SeenEmission
from .sums import (
    PassRecord,
    PassSums,
    add_stats,
    check_layout,
    prefixed,
    section,
    stats_counters,
)
from .timing import film_streams, needs_time, traced_pixels_per_step
from .wavefront import chunks, make_sampler, mapped_samples, native_samples


def render_job(
    scene: mi.Scene,
    observers: list[Observer],
    settings: RenderSettings,
    progress: bool = False,
    path: PathSettings | None = None,
    broken_density: bool = False,
    animation=None,
    broken_time: bool = False,
    aovs: tuple[str, ...] = (),
    driver=None,
    run_passes=None,
) -> tuple[dict, dict]:
    """Render all observers; returns (images by name, stats).

    ``run_passes(renderer, progress, driver) -> dict``: where the passes run
    instead of this process (mvpt.workers.driver.Pool.run: on Ray workers,
    merged into the renderer, ``driver.after_pass`` after each merge), its
    dict in ``stats["workers"]``.

    AOVs (mvpt.integrators.aovs): the channels of ``settings.aov_names()`` and
    ``aovs`` (callers that need features, e.g. a denoiser; "background" there
    adds the environment seen, as rgba does, and "emitter" the share of rays
    that see emission directly), from one pass after the render's,
    in ``stats["_aovs"]`` ({view: {channel: array}}); their counters in
    ``stats["aov"]``.  The images are the same with or without them.

    Passes: see mvpt.integrators.schedule (spp mode, time mode, adaptive).
    Motion (``animation`` moves geometry, or the shutters differ): every pass
    is a sequence of time steps (mvpt.integrators.timing); the geometry is set
    to each step's time and put back as loaded when rendering ends.

    Time-budget multi-view renders: the share choice first (mvpt.integrators.choice;
    a resumed render, ``driver.resume``, reuses the checkpoint's).

    ``driver`` (mvpt.checkpoint.Checkpoints): ``driver.start(renderer)`` before
    the first pass (a resumed render adds its sums), ``driver.after_pass(renderer)``
    after each (True: stop there, the render interrupted).

    ``path``, ``broken_density`` and ``broken_time`` build deliberately broken
    estimators for tests (uniform densities in the weights whatever the map;
    sharing with observers whose shutter is closed).
    """
    with kernel_log() as log:
        asked = set(settings.aov_names()) | set(aovs)
        channels = tuple(n for n in (*AOVS, "emitter") if n in asked)
        background = settings.rgba or "background" in aovs
        channels = channels or (("alpha",) if background else ())
        with bound_animation(animation, scene) as bound:

            def make(s: RenderSettings, views: list[Observer]) -> Renderer:
                r = Renderer(scene, views, s, path, broken_density, broken_time)
                r.set_motion(bound)
                return r

            resumed = getattr(driver, "resume", None)
            renderer = chosen_renderer(
                make, settings, observers, resumed, workers=run_passes is not None
            )
            workers = None
            if driver is not None:
                driver.start(renderer)
            if run_passes is not None:
                workers = run_passes(renderer, progress, driver)
            elif driver is None:
                renderer.run(progress)
            else:
                for _ in renderer.passes(progress):
                    if driver.after_pass(renderer):
                        break
            if channels:
                aov_images, aov_stats = render_aovs(
                    scene, renderer.cameras, channels, settings.aov_spp, settings.seed,
                    settings.wavefront_size, bound, background,
                )  # fmt: skip
        images, stats = renderer.finish()
        if channels:
            stats["_aovs"], stats["aov"] = aov_images, aov_stats
        if workers is not None:
            stats["workers"] = workers
    stats["compile_seconds"] = log.compile_seconds  # the set-up's included
    return images, stats


@contextmanager
def bound_animation(animation, scene: mi.Scene):
    """The animation bound to the scene (None where nothing moves), the scene
    put back as loaded on leaving."""
    bound = animation.bind(scene) if animation is not None and not animation.is_static else None
    try:
        yield bound
    finally:
        if bound is not None:
            bound.restore()


class Renderer:
    """Passes of native samples over all observers, with any method (METHODS)."""

    def __init__(self, scene, observers, settings, path, broken_density, broken_time):
        settings = settings.for_observers(observers)  # method "auto" resolved for the rig
        self.scene, self.observers, self.settings = scene, observers, settings
        self.cameras = CameraArray(observers)
        self.halves: tuple[Film, Film] | None = None
        self.path = path or PathSettings(max_depth=settings.max_depth, rr_depth=settings.rr_depth)
        self.broken_density = broken_density
        self.stats: dict = {"passes": 0}
        #: Seconds spent rendering passes so far (what a time budget counts).
        self.seconds = 0.0
        #: Seconds of it, and of finish, spent compiling kernels (mvpt.kernels).
        self.compile_seconds = 0.0
        self.timed = settings.time is not None
        #: Time mode: the side estimators size their share from measured speeds
        #: (off in render_pass_sums: counts a function of the pass's spp).
        self.timed_sides = self.timed
        #: The passes merged in so far, in order (mvpt.integrators.sums).
        self.records: list[PassRecord] = []
        self.adaptive = settings.adaptive
        self.schedule = Schedule(settings, observers, broken_time)
        self.method = METHODS[settings.method](
            scene, observers, settings, self.schedule.spp_pass, broken_time
        )
        #: Motion passes: each observer's film-point stream (timing.film_streams).
        self.film_streams = film_streams(observers, self.method.groups)
        #: Native samples per pixel: this pass's and the totals.
        self.sample_map = SampleMap(self.cameras)
        self.adaptive_sampler = AdaptiveSampler(self.sample_map) if self.adaptive else None
        self.pixels_per_view = np.array([o.pixel_count for o in observers])
        # Adaptive and motion passes have varying counts per pixel: the
        # independent sampler fits them (Mitsuba's stratified samplers do not).
        self.map_sampler = make_sampler("independent", 1)
        self.seen: SeenEmission | None = None
        #: The chunks' launches, frozen (mvpt.integrators.frozen) or traced each time.
        self.launch = frozen.Launch() if settings.freeze_kernels else frozen.traced
        #: The share choice made before this renderer (mvpt.integrators.choice; None: none).
        self.share_choice: ShareChoice | None = None
        self.set_motion(None)

    def set_motion(self, bound) -> None:
        """Whether passes are time steps (``bound``: the animation bound to the
        scene, None where nothing moves), and what follows from it: the side
        estimators, the control variate, the films, the plan, the context."""
        self.bound = bound
        self.motion = needs_time(self.observers, bound is not None)
        if self.motion and self.adaptive:
            raise MvptError(
                "adaptive sampling of animations or of differing shutters is not available yet",
                key="adaptive",
            )
        self.set_side_estimators()
        s = self.settings
        #: The control variate: as asked, or by default where the two half
        #: films are independent anyway (adaptive: its error estimate; motion:
        #: a film sequence per pass).  See :data:`mvpt.job.RenderSettings`.
        cv = s.control_variate
        self.control_variate = cv if cv is not None else self.adaptive or self.motion
        #: Whether pixels' weight sums vary (the control variates have work):
        #: shifted samples, or a wide filter's splats in a static scene.
        self.weights_vary = self.method.shifts_samples or (
            self.cameras.filters.any and not self.motion
        )
        self.make_films()
        traced = None
        if self.motion:
            groups = self.method.groups
            traced = traced_pixels_per_step(self.observers, groups, self.pixels_per_view)
        independent_halves = self.adaptive or (self.control_variate and self.weights_vary)
        self.schedule.configure(self.motion, independent_halves, self.method.groups, traced)
        self.ctx = self.method.context(self.scene, self.cameras, self.path, self.stats)
        self.ctx.emission_map = self.emission_map
        # (Recordings refer to the films and tables by identity: new ones, new recordings.)
        self.launch.clear()
        self.ctx.launch = self.launch

    def set_side_estimators(self) -> None:
        """The side estimators (mvpt.integrators.side) of static, uniform
        passes, in the order they are folded in: the method's own, then the
        emission seen directly (``self.seen``; None: the paths estimate it).
        Each is built once (they trace rays to find their pixels)."""
        s = self.settings
        static_uniform = not self.motion and not self.adaptive
        if not (s.seen_emission > 0 and static_uniform):
            self.seen = None
        elif self.seen is None:
            self.seen = SeenEmission(
                self.scene, self.cameras, s.seen_emission, s.seed, s.wavefront_size,
                samples_per_path=self.cameras.count if self.method.shifts_samples else 1,
            )  # fmt: skip
        #: Where the paths add the emission seen directly (RenderContext.emission_map).
        self.emission_map = self.seen.paths_map() if self.seen is not None else None
        self.sides = []
        if static_uniform:
            self.sides = list(self.method.side_estimators(self.scene, self.cameras, s, self.path))
        if self.seen is not None:
            self.sides.append(self.seen)
        for side in self.sides:
            side.launch = self.launch
            side.emission_map = self.emission_map

    def make_films(self) -> None:
        """Even and odd passes go to two half films: their difference is the
        error estimate, and each one's radiance is the other's control variate.
        Sub-pixel bins where samples are shifted between different cameras
        (the multi-view method, but for the frames of one still camera, which
        are merged) and the control variate is on: their splats land anywhere
        in a pixel.  Without it, one bin: splats into a 4x smaller film (the
        emitter control variate then works per pixel)."""
        shifted = self.method.shifts_samples and self.control_variate
        groups = self.method.groups
        if shifted and self.motion and groups is not None:
            shifted = len(set(groups.tolist())) > 1
        # The weight sums C serve the control variates (and their tests' weight-sum
        # check); with the emission seen directly on its own neither runs, and
        # the pass sums carry no C.
        weights = self.control_variate or self.seen is None
        layout = (shifted, weights)
        if self.halves is None or self.film_layout != layout:
            self.halves = tuple(Film(self.cameras, shifted, weights) for _ in range(2))
            self.film_layout = layout

    # -- the pass loop ----------------------------------------------------------
    def run(self, progress: bool) -> None:
        for _ in self.passes(progress):
            pass

    def passes(self, progress: bool = False) -> Iterator[int]:
        """Render pass after pass; yields the number of passes done after each.

        The time budget counts only the time spent in here (``self.seconds``),
        not the time between a yield and the next resumption, so that
        renderers driven in turn, pass by pass (mvpt.integrators.interleaved),
        each get their whole budget under the same machine load.
        """
        budget = self.settings.time or 0.0
        resumed = time.perf_counter()

        def elapsed() -> float:
            return self.seconds + time.perf_counter() - resumed

        with progress_bar(progress) as bar:
            task = None
            if bar is not None:
                total = budget if self.timed else self.schedule.passes_wanted
                name = f"{self.settings.method} [{len(self.observers)} views]"
                task = bar.add_task(name, total=total)
            # (Resumed: the passes merged in by add_sums are done.)
            pass_index = len(self.records)
            if [r.index for r in self.records] != list(range(pass_index)):
                missing = sorted(set(range(pass_index)) - {r.index for r in self.records})
                raise MvptError(f"pass {missing[0]} is missing from the sums merged in")
            resuming = pass_index > 0
            spp = self.next_spp(budget - elapsed()) if resuming else self.schedule.pass_spp(0)
            while spp > 0:
                t_pass = time.perf_counter()
                with kernel_log() as log:
                    self.render_pass(pass_index, spp)
                self.compile_seconds += log.compile_seconds
                self.records.append(PassRecord(pass_index, spp, time.perf_counter() - t_pass))
                pass_index += 1
                self.count_passes()
                self.schedule.grow(pass_index, self.pass_cost())
                error = self.measure_error()
                if bar is not None:
                    done = min(elapsed(), budget) if self.timed else pass_index
                    bar.update(task, completed=done, description=self.progress_text(error))
                self.seconds += time.perf_counter() - resumed
                yield pass_index
                resumed = time.perf_counter()
                spp = self.next_spp(budget - elapsed())
        self.seconds += time.perf_counter() - resumed

    def measure_error(self) -> float | None:
        """Adaptive renders, once both pilots are merged: the error estimate of
        the halves, kept in the last pass's record (what target_error and the
        progress bar read); None otherwise."""
        if not self.adaptive or len(self.records) < PILOT_PASSES:
            return None
        error = self.adaptive_sampler.measure(self.halves)
        self.records[-1] = replace(self.records[-1], error=error)
        return error

    def pass_cost(self) -> tuple[float, float]:
        return pass_cost([r.spp for r in self.records], [r.seconds for r in self.records])

    def next_spp(self, seconds_left: float) -> int:
        """The spp of the pass after those merged in (0: done), schedule.next_spp."""
        last = self.records[-1]
        error = last.error if self.adaptive and len(self.records) >= PILOT_PASSES else None
        cost = self.pass_cost()
        return self.schedule.next_spp(
            len(self.records), seconds_left, (last.spp, last.seconds), cost, error
        )

    def count_passes(self) -> None:
        """The stats' pass count and spp per pass, from the records."""
        self.stats["passes"] = len(self.records)
        self.stats["pass_spp"] = [r.spp for r in self.records]

    def progress_text(self, error: float | None) -> str:
        spp = self.sample_map.total.sum() / self.cameras.pixel_total
        return f"{spp:.0f} spp" + (f", rel. error {error:.4f}" if error else "")

    # -- one pass -----------------------------------------------------------------
    def render_pass(self, pass_index: int, spp: int, counts: np.ndarray | None = None) -> None:
        """One pass: a sequence of time steps, from the sample map (``counts``:
        the map given, else from the halves), or uniform."""
        film = self.halves[pass_index % 2]
        if self.motion:
            self.render_time_steps(film, pass_index, spp)
        elif self.adaptive and pass_index >= PILOT_PASSES:
            self.render_adaptive(film, pass_index, counts)
        else:
            # A side estimator whose paths join the pass's film fixes their map first.
            maps = [side.plan(film, spp, self.timed_sides) for side in self.sides]
            extra_map = next((m for m in maps if m is not None), None)
            self.sample_map.set_uniform(spp)
            self.sample_map.record()
            t_paths = time.perf_counter()
            self.render_uniform(film, pass_index, spp, extra_map)
            path_seconds = time.perf_counter() - t_paths if self.timed_sides else None
            for side in self.sides:
                side.render_pass(spp, path_seconds)
            if self.adaptive:  # the pilots: each pixel's sequences go on
                self.adaptive_sampler.advance(pass_index % 2)
        film.add_samples(spp)
        # Nothing left queued (a side estimator's last scatters): it would be
        # traced into the next kernel launched, the next pass's or another
        # renderer's, and make it a new kernel, compiled inside a budget.
        dr.eval()
        dr.sync_thread()

    def render_uniform(self, film: Film, pass_index: int, spp: int, extra_map=None) -> None:
        """spp samples in every pixel, stratified by the configured sampler; the
        film points on their sequences (Schedule.film_sequence); ``extra_map``:
        the pass's extra paths' (Chunk.extra_map)."""
        sampler = self.schedule.pass_sampler(spp)
        strata = self.schedule.uniform_strata(pass_index, film, self.halves)
        vertex_strata = self.settings.first_vertex_strata
        patterns = self.method.patterns(self.schedule.view_pattern_seed(pass_index), spp)
        total = self.cameras.pixel_total * spp
        for ci, (start, count) in enumerate(chunks(total, spp, self.method.max_lanes)):
            seed = self.schedule.chunk_seed(pass_index, 0, ci)
            samples = native_samples(
                self.cameras, sampler, spp, start, count, seed, strata, vertex_strata
            )
            chunk = Chunk(film, sampler, samples, seed, patterns=patterns, extra_map=extra_map)
            self.render_chunk(chunk)

    def render_adaptive(self, film: Film, pass_index: int, counts: np.ndarray | None) -> None:
        """An adaptive pass: the sample map from the halves' error estimate (or
        ``counts``, the one given), each pixel's film points going on along
        its half's sequence."""
        sampler, half = self.adaptive_sampler, pass_index % 2
        if counts is None:
            sampler.set_map(self.halves, self.schedule.spp_pass)
        else:
            self.sample_map.counts = np.asarray(counts, dtype=np.uint32)
        self.sample_map.record()
        first = sampler.pixel_counters[half]
        strata = self.schedule.map_strata(pass_index, first, self.sample_map.counts)
        self.render_mapped(film, pass_index, 0, self.schedule.spp_pass, None, strata)
        sampler.advance(half)

    def render_time_steps(self, film: Film, pass_index: int, spp: int) -> None:
        """A motion pass: its time steps in turn, the geometry posed at each
        step's time, the film points of each stream counting up over the steps."""
        sequence_seed = self.schedule.film_sequence(pass_index)
        counters = np.zeros(len(self.observers), dtype=np.uint32)
        for step_index, step in enumerate(self.schedule.time_steps(pass_index, spp)):
            if self.bound is not None:
                self.bound.set_time(step.t)
            # step.spp native samples per pixel of every traced (open) observer.
            traced_pixels = np.repeat(step.traced_host, self.pixels_per_view)
            self.sample_map.counts = traced_pixels.astype(np.uint32) * np.uint32(step.spp)
            self.sample_map.record()
            strata = self.schedule.step_strata(sequence_seed, self.film_streams, counters, step)
            self.render_mapped(film, pass_index, step_index, None, step, strata)

    def render_mapped(self, film, pass_index, step_index, n_ref, step, strata) -> None:
        """sample_map.counts samples per pixel (adaptive map, n_ref its mean
        spp; or the open observers, n_ref None); ``strata``: see
        :func:`~mvpt.integrators.wavefront.mapped_samples`."""
        counts = self.sample_map.counts
        cumulative = exclusive_sums(mi.UInt32, counts)
        # D = n(p) / n_ref: the native density each estimator divides by.
        density_host = counts.astype(np.float32) / np.float32(n_ref or 1)
        if self.broken_density:
            density_host = np.ones_like(density_host)
        density = jit_array(mi.Float, np.maximum(density_host, 1e-30))
        density_map = density if n_ref is not None else None
        lanes = self.sample_map.lanes
        for ci, (start, count) in enumerate(chunks(lanes, 1, self.method.max_lanes)):
            seed = self.schedule.chunk_seed(pass_index, step_index, ci)
            samples = mapped_samples(
                self.cameras, self.map_sampler, cumulative, density, start, count, seed, strata
            )
            self.render_chunk(Chunk(film, self.map_sampler, samples, seed, density_map, step))

    def render_chunk(self, chunk: Chunk) -> None:
        self.method.render_chunk(self.ctx, chunk)
        # Kernel launches are asynchronous: wait, so that time budgets and the
        # progress bar measure finished work (queued scatters included).
        dr.eval()
        dr.sync_thread()
        # Dr.Jit's kernel history keeps every launch's IR until it is read: read
        # it every chunk, or a pass of many chunks holds gigabytes of it (sphere:200
        # at 256x256, 655 chunks a pass: 6.3 GiB peak before; see docs/tuning.md).
        flush_kernel_log()

    # -- pass sums (mvpt.integrators.sums) ------------------------------------------
    def sums(self) -> PassSums:
        """Host copies of every running sum and the passes merged in."""
        arrays, counters, state = {}, {}, {}
        for h, film in enumerate(self.halves):
            a, c = film.sums()
            arrays |= prefixed(f"half{h}", a)
            counters |= prefixed(f"half{h}", c)
        for side in self.sides:
            a, c, st = side.sums()
            arrays |= prefixed(side.key, a)
            counters |= prefixed(side.key, c)
            state |= prefixed(side.key, st)
        arrays["sample_map/total"] = self.sample_map.total.copy()
        if self.adaptive:
            for h, c in enumerate(self.adaptive_sampler.pixel_counters):
                arrays[f"adaptive/counters{h}"] = c.copy()
        counters |= prefixed("stats", stats_counters(self.stats))
        counters |= {"seconds": self.seconds, "compile_seconds": self.compile_seconds}
        state["time_pass_spp"] = getattr(self.schedule, "time_pass_spp", None)
        state["failing_pairs"] = self.ctx.failing_pairs
        if self.share_choice is not None:
            state["share_choice"] = self.share_choice.as_dict()
        return PassSums(arrays, counters, tuple(self.records), state)

    def zero_sums(self) -> None:
        """Every running sum back to 0, no passes merged (the state is kept)."""
        for film in self.halves:
            film.zero()
        for side in self.sides:
            side.zero_sums()
        self.sample_map.total[:] = 0
        if self.adaptive:
            for c in self.adaptive_sampler.pixel_counters:
                c[:] = 0
            self.adaptive_sampler.errors = []
        add_stats(self.stats, stats_counters(self.stats), scale=0)
        self.seconds = self.compile_seconds = 0.0
        self.records = []
        self.count_passes()

    def add_sums(self, s: PassSums) -> None:
        """Add ``s`` (of this render's layout: MvptError otherwise, or where one of
        its passes is merged in already) into the live accumulators; its state
        replaces the renderer's where its passes are the later ones."""
        check_layout(self.sums_layout(), s.layout, "sums")
        mine = {r.index for r in self.records}
        twice = sorted(mine & set(s.passes))
        if twice:
            raise MvptError(f"pass {twice[0]} is merged in already: add each pass once")
        later = max(s.passes, default=-1) > max(mine, default=-1)
        for h, film in enumerate(self.halves):
            a, c, _ = section(s, f"half{h}")
            film.add_sums(a, c)
        for side in self.sides:
            a, c, st = section(s, side.key)
            side.add_sums(a, c, st if later else None)
        self.sample_map.total += s.arrays["sample_map/total"]
        if self.adaptive:
            for h, c in enumerate(self.adaptive_sampler.pixel_counters):
                c += s.arrays[f"adaptive/counters{h}"]
        _, stats, _ = section(s, "stats")
        add_stats(self.stats, stats)
        self.seconds += s.counters.get("seconds", 0.0)
        self.compile_seconds += s.counters.get("compile_seconds", 0.0)
        self.records = sorted([*self.records, *s.records], key=lambda r: r.index)
        if self.adaptive:
            self.adaptive_sampler.errors = [r.error for r in self.records if r.error is not None]
        self.count_passes()
        if later and s.state.get("time_pass_spp") is not None:
            self.schedule.time_pass_spp = s.state["time_pass_spp"]
        if later and s.state.get("failing_pairs") is not None:
            self.ctx.failing_pairs = s.state["failing_pairs"]

    def sums_layout(self) -> dict:
        """The array names, dtypes and shapes of :meth:`sums` (PassSums.layout)."""
        if getattr(self, "_layout", None) is None:
            self._layout = self.sums().layout
        return self._layout

    def skip_pass(self, pass_index: int, spp: int) -> None:
        """Advance the cursor counts (mvpt.integrators.sums) as pass ``pass_index``
        of ``spp`` would, rendering nothing and recording no pass."""
        self.halves[pass_index % 2].add_samples(spp)
        for side in self.sides:  # (none in motion and adaptive renders)
            side.skip_pass(spp)

    def adaptive_map(self, pass_index: int) -> tuple[np.ndarray, np.ndarray]:
        """Adaptive pass ``pass_index`` after the pilots, from the merged halves:
        its sample map (native samples per global pixel) and its half's
        per-pixel film-sequence counters, what a worker renders it with."""
        self.adaptive_sampler.set_map(self.halves, self.schedule.spp_pass)
        counters = self.adaptive_sampler.pixel_counters[pass_index % 2]
        return self.sample_map.counts.copy(), counters.copy()

    def render_pass_sums(
        self, pass_index: int, spp: int, before=None, adaptive_map=None
    ) -> PassSums:
        """Pass ``pass_index`` of ``spp`` rendered alone, from zeroed sums: its own
        sums (what a worker returns), the renderer's merged state left as it was.

        Its film points start where the passes before it ended: where this
        renderer's merged passes end (``before`` None), or after passes 0 ..
        pass_index - 1 of the spp in ``before`` (a worker that has not merged
        them).  The side estimators use spp-mode counts (a function of spp).
        Adaptive passes after the pilots: with ``adaptive_map`` = (counts,
        counters) of :meth:`adaptive_map` (the driver's), else from this
        renderer's merged halves (``before`` None only)."""
        mapped = self.adaptive and pass_index >= PILOT_PASSES and not self.motion
        if mapped and adaptive_map is None:
            if before is not None:
                raise MvptError(
                    f"adaptive pass {pass_index} needs its sample map from the merged half films"
                    " of the passes before it (Renderer.adaptive_map)",
                    key="adaptive",
                )
            adaptive_map = self.adaptive_map(pass_index)
        live = self.sums()
        self.zero_sums()
        if before is None:
            self.add_sums(live.cursor())
        else:
            if len(before) != pass_index:
                raise MvptError(f"pass {pass_index} needs the spp of the {pass_index} before it")
            for j, n in enumerate(before):
                self.skip_pass(j, int(n))
        counts = None
        if mapped:
            counts, counters = adaptive_map
            self.adaptive_sampler.pixel_counters[pass_index % 2][:] = counters
        cursor = self.sums()
        self.timed_sides = False
        t0 = time.perf_counter()
        try:
            with kernel_log() as log:
                self.render_pass(pass_index, spp, counts)
            self.compile_seconds += log.compile_seconds
            seconds = time.perf_counter() - t0
            self.seconds += seconds
            out = self.sums().less(cursor, [PassRecord(pass_index, spp, seconds)])
        finally:
            self.timed_sides = self.timed
            self.zero_sums()
            self.add_sums(live)
        return out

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

    def preview(self) -> dict:
        """The images of the passes so far (as :meth:`finish` forms them), the
        render's stats left as they were (a checkpoint's previews)."""
        stats, self.stats = self.stats, copy.deepcopy(self.stats)
        try:
            images, _ = self.finish_images()
        finally:
            self.stats = stats
        return images

    def finish(self) -> tuple[dict, dict]:
        """The images (the half films combined, the side estimators folded in) and the
        stats; ``stats["compile_seconds"]``: :attr:`compile_seconds`, finish included."""
        with kernel_log() as log:
            images, stats = self.finish_images()
        self.compile_seconds += log.compile_seconds
        stats["compile_seconds"] = self.compile_seconds
        return images, stats

    def finish_images(self) -> tuple[dict, dict]:
        stats = self.stats
        images, stats["control_variate"], stats["_weight_sums"] = combine_halves(
            *self.halves, self.control_variate, self.fixed_beta()
        )
        stats["nonfinite_samples"] = sum(h.nonfinite_count() for h in self.halves)
        n = sum(h.spp for h in self.halves)
        for side in self.sides:
            images = side.add_to(images, n)
            stats[side.key] = side.summary()
            stats["nonfinite_samples"] += side.nonfinite_count()
        if self.bound is not None:
            stats["seconds_setting_geometry"] = self.bound.seconds_spent()
        stats.update(self.schedule.stats())
        if (launches := self.launch.stats()) is not None:
            stats["frozen"] = launches
        if self.share_choice is not None:
            stats["share_choice"] = self.share_choice.as_dict()
        if "contributions" in stats:
            stats["contributions_per_path"] = stats["contributions"] / max(stats["paths"], 1)
        per_view_spp = self.sample_map.per_observer(self.sample_map.total)
        stats["spp"] = {o.name: float(per_view_spp[o.name].mean()) for o in self.observers}
        if self.adaptive:
            stats["adaptive_sampling"] = self.adaptive_sampler.stats()
            stats["_maps"] = self.adaptive_sampler.maps(self.halves, per_view_spp)
        return images, stats
