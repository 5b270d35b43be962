"""More native paths where the multi-view method cannot share (multi-view, static passes).

A surface the method does not share (a delta lobe, a plugin it does not
know) or whose glossy lobe is so sharp that no other observer's view falls
in it gets, per native sample, one contribution: its own path.  At equal
time the multi-view method traces fewer paths per pixel than the independent
method, so there it is worse than the independent method by the ratio of
their costs per path (on a sharp glossy sphere, a few per cent of the
pixels can hold most of the multi-view method's variance).

So the *unshared pixels* U, those with a corner whose ray (lens centre, time
0; :func:`~mvpt.integrators.emitter_cv.corner_values`) meets such a surface
(a glossy one where :meth:`~mvpt.sharing.materials.MaterialTable.sharp_for_rig`
holds; :func:`unshared_pixels`),
get (u - 1) spp more paths per pass than the pass's spp, traced by the
independent method into a film of their own; every pixel q of U is then

    I_q = (S_mv,q + S_extra,q) / (n_mv + n_extra,q),

S the sums of each film and n their samples per pixel: two unbiased
estimates of I_q weighted by counts that the map fixes, so I_q is unbiased
whatever U and u are.  (A pixel of U that also receives shared
contributions keeps them; its weight is then not the best one, but fixed.)

How many: the allocation that minimises variance x time gives a pixel
samples in proportion to sigma / sqrt(cost) (Neyman).  A shared pixel's
native sample brings about K contributions, so its variance per sample is
about sigma^2 / K at the multi-view method's cost c_mv per path; an unshared
one's is sigma^2 at the independent cost c_ind:

    u = sqrt(K c_mv / c_ind).

In time mode c_mv and c_ind are this render's measured seconds per path (the
pass's multi-view paths; this estimator's earlier passes but the first, of
MIN_TIMED_LANES paths or more); until then and in spp mode (reproducible)
c_mv / c_ind = DEFAULT_COST_RATIO.  The
counts depend on timings, never on the estimator's random numbers.
Box-filter observers only (:func:`box_pixels`): a tent or gaussian sample
splats into neighbours too, and for a neighbour outside U the extra film is
no estimate of I_q (docs/tuning.md, ``unshared_paths``, has what was tried).
The extra paths' film points follow each pixel's
own sequence, and where the main paths' do (``vertex_strata``) so do their
first vertex's light, bounce and lobe samples: a sharp highlight's light
samples are stratified over the pixel's extra paths, not drawn at random.

Tent and gaussian observers: more native samples instead
(:func:`native_counts`).  Their unshared pixels, but for those within the
filter's reach of the film's edge (:meth:`~mvpt.camera.CameraArray.edge_band`),
get m spp of the pass's own native samples where the others get spp: a
static pass is then a mapped pass (mvpt.adaptive) with n_ref = spp, and the
multi-view weights divide by D_j = n_j / n_ref as an adaptive pass's do, so
the image is unbiased whatever the map.  Interior film points are uniform on
each pixel's square and the band keeps one count, so n(p(x)) cover(x) is the
density at x everywhere.  Such a sample costs a multi-view path, not an
independent one, but is splatted over the filter as every native sample is
(a sample of an extra film could only be kept in its own pixel, worth the
filter's int f^2 of one); with equal costs Neyman gives
m = sqrt(K r), r = NATIVE_VARIANCE_RATIO the unshared pixels' variance per
sample over K times the shared ones' (docs/tuning.md, ``unshared_paths``).
"""

from __future__ import annotations

import math
import time

import drjit as dr
import mitsuba as mi
import numpy as np

from ..camera import CameraArray
from ..film import Film
from ..sharing.materials import NONE, MaterialTable
from . import independent
from .context import Chunk, RenderContext
from .emitter_cv import corner_values, pixel_corners
from .frozen import traced
from .pathcore import PathSettings
from .sums import add_stats, prefixed, stats_counters
from .wavefront import chunk_seed, counted_samples, make_sampler

#: Chunk index of the per-render seed of this estimator's film sequence.
SEQUENCE_SEED = 0xE57A
#: c_mv / c_ind before any pass is measured, and in spp mode (about what a
#: glossy grid rig measures).
DEFAULT_COST_RATIO = 2.0
#: Fewest extra paths in a pass whose time measures c_ind.
MIN_TIMED_LANES = 1 << 16
#: Time mode: the fewest extra paths a launch takes but the first (render_pass).
MIN_LAUNCH_LANES = 1 << 16
#: Tent and gaussian views: the unshared pixels' variance per native sample
#: over K times the shared pixels' (m = sqrt(K r), module docstring).
NATIVE_VARIANCE_RATIO = 2.0
#: A deliberately broken estimator, for the test that must fail on it: the
#: unshared pixels divided by the multi-view samples alone.
BROKEN_COUNTS = False


def unshared_pixels(
    scene: mi.Scene, cameras: CameraArray, materials: MaterialTable, alpha_limit: float
) -> np.ndarray:
    """Per global pixel: does a ray through one of its corners meet a surface
    that is not shared (NONE) or a glossy lobe too sharp for the rig
    (:meth:`~mvpt.sharing.materials.MaterialTable.sharp_for_rig`; the estimator
    leaves the sharpest of them out, ``too_sharp_to_share``)?"""

    def unshared(si: mi.SurfaceInteraction3f) -> mi.Color3f:
        mode, alpha = materials.lookup(si, True)
        sharp = materials.sharp_for_rig(mode, alpha, cameras.spread_at(si.p), alpha_limit)
        hit = si.is_valid() & ((mode == NONE) | sharp)
        return mi.Color3f(dr.select(hit, 1.0, 0.0))

    flags = []
    for k, obs in enumerate(cameras.observers):
        hits = corner_values(scene, cameras, k, obs.width, obs.height, 1, unshared)[..., 0]
        flags.append((sum(pixel_corners(hits)) > 0).ravel())
    return np.concatenate(flags)


def box_pixels(cameras: CameraArray) -> np.ndarray:
    """Per global pixel: is its view's filter the box (the only one the extra paths take)?"""
    return np.concatenate(
        [np.full(o.pixel_count, o.pixel_filter == "box") for o in cameras.observers]
    )


def native_counts(pixels: np.ndarray, cameras: CameraArray) -> np.ndarray | None:
    """Per global pixel, the native samples per spp of a static pass: m =
    round(sqrt(K NATIVE_VARIANCE_RATIO)) in the unshared pixels (``pixels``)
    of tent and gaussian observers but for their edge bands, 1 elsewhere;
    None where no pixel gets more (module docstring)."""
    m = round(math.sqrt(len(cameras.observers) * NATIVE_VARIANCE_RATIO))
    more = pixels & ~box_pixels(cameras)
    for band in cameras.edge_band():
        more[band] = False
    if m <= 1 or not more.any():
        return None
    return np.where(more, np.uint32(m), np.uint32(1))


class UnsharedPaths:
    """Extra independent paths in the unshared pixels, in a film of their own;
    a side estimator (mvpt.integrators.side)."""

    key = "unshared_paths"

    def __init__(
        self,
        scene: mi.Scene,
        cameras: CameraArray,
        pixels: np.ndarray,
        seed: int,
        max_lanes: int,
        path: PathSettings | None = None,
    ):
        self.scene, self.cameras = scene, cameras
        #: The settings of its paths (the main paths').
        self.path = path or PathSettings()
        #: The first vertex's samples on the film points' sequences (as the main paths').
        self.vertex_strata = False
        self.pixels = pixels
        self.film = Film(cameras, sub_bins=False, weights=False)
        self.sequence = chunk_seed(seed, 0, SEQUENCE_SEED)
        self.seed = seed
        self.max_lanes = max_lanes
        self.sampler = make_sampler("independent", 1)
        self.launch = traced
        self.observer_count = len(cameras.observers)
        #: Extra paths per global pixel so far (the next index in its film sequence).
        self.total = np.zeros(cameras.pixel_total, dtype=np.uint32)
        self.stats: dict = {}
        self.passes = 0
        self.seconds = 0.0
        #: Seconds per extra path (see render_pass); None: not measured yet.
        self.path_seconds: float | None = None
        #: Time mode: extra paths per unshared pixel owed to the next launch.
        self.owed = 0

    # -- pass sums (mvpt.integrators.side) -------------------------------------------
    def sums(self) -> tuple[dict, dict, dict]:
        arrays, counters = self.film.sums()
        arrays = {**prefixed("film", arrays), "total": self.total.copy()}
        counters = {**prefixed("film", counters), "passes": self.passes}
        counters.update(seconds=self.seconds, **prefixed("stats", stats_counters(self.stats)))
        return arrays, counters, {"path_seconds": self.path_seconds, "owed": self.owed}

    def add_sums(self, arrays: dict, counters: dict, state: dict | None) -> None:
        film = {k[5:]: v for k, v in arrays.items() if k.startswith("film/")}
        self.film.add_sums(film, {"spp": counters["film/spp"]})
        self.total += arrays["total"]
        self.passes += counters["passes"]
        self.seconds += counters["seconds"]
        stats = {k[6:]: v for k, v in counters.items() if k.startswith("stats/")}
        add_stats(self.stats, stats)
        if state is not None:
            self.path_seconds, self.owed = state["path_seconds"], state["owed"]

    def zero_sums(self) -> None:
        self.film.zero()
        self.total[:] = 0
        self.passes = 0
        self.seconds = 0.0
        add_stats(self.stats, stats_counters(self.stats), scale=0)

    def skip_pass(self, spp: int) -> None:
        n_extra = self.extra_count(spp, None)
        if n_extra > 0:
            self.total += np.where(self.pixels, np.uint32(n_extra), np.uint32(0))
            self.passes += 1

    def extra_count(self, spp: int, mv_seconds: float | None) -> int:
        """Extra paths per unshared pixel for a pass of ``spp`` multi-view
        samples per pixel that took ``mv_seconds`` (None: spp mode):
        (u - 1) spp with u = sqrt(K c_mv / c_ind) (module docstring)."""
        ratio = DEFAULT_COST_RATIO
        if mv_seconds is not None and self.path_seconds is not None:
            c_mv = mv_seconds / (spp * self.pixels.size)
            ratio = c_mv / self.path_seconds
        u = math.sqrt(self.observer_count * ratio)
        return max(0, round((u - 1.0) * spp))

    def render_pass(self, spp: int, mv_seconds: float | None = None) -> None:
        """:meth:`extra_count` more paths in every unshared pixel (the pass's
        multi-view paths took ``mv_seconds``).  In time mode, after the first
        launch (a warm-up pass compiles its kernel), they are owed until there are
        MIN_LAUNCH_LANES of them: a launch has a fixed cost (tracing the path
        kernel) that a few thousand paths do not pay for.  What is still owed at
        the end is not rendered; the counts depend on timings only."""
        n_extra = self.extra_count(spp, mv_seconds)
        if mv_seconds is not None:
            self.owed += n_extra
            if self.passes > 0 and self.owed * int(self.pixels.sum()) < MIN_LAUNCH_LANES:
                return
            n_extra, self.owed = self.owed, 0
        if n_extra == 0:
            return
        t0 = time.perf_counter()
        counts = np.where(self.pixels, np.uint32(n_extra), np.uint32(0))
        lanes = int(counts.sum(dtype=np.int64))
        ctx = RenderContext(self.scene, self.cameras, self.path, self.stats, launch=self.launch)
        for samples in counted_samples(
            self.cameras, self.sampler, counts, self.total, self.sequence,
            self.seed, self.passes, SEQUENCE_SEED + 1, self.max_lanes, self.vertex_strata,
        ):  # fmt: skip
            independent.render_chunk(ctx, Chunk(self.film, self.sampler, samples, self.seed))
            dr.sync_thread()  # (the kernels run asynchronously: the time must see them)
        self.total += counts
        seconds = time.perf_counter() - t0
        # The cost per path: the fastest pass but the first (it compiles the
        # kernels), of passes large enough that their fixed cost does not count
        # (else c_mv / c_ind stays DEFAULT_COST_RATIO: a small pass's cost per
        # path is mostly its fixed cost, which would make u = 1).
        if self.passes > 0 and lanes >= MIN_TIMED_LANES:
            per_path = seconds / lanes
            self.path_seconds = min(per_path, self.path_seconds or per_path)
        self.passes += 1
        self.seconds += seconds

    def add_to(self, images: dict[str, np.ndarray], n_mv: float) -> dict[str, np.ndarray]:
        """The multi-view images (``n_mv`` samples per pixel) with the extra
        paths added in: (n_mv I_mv + S_extra) / (n_mv + n_extra) per pixel."""
        n_extra = self.total.astype(np.float32)[:, None]
        if BROKEN_COUNTS:
            n_extra = np.zeros_like(n_extra)
        extra = self.cameras.split_pixels(self.film.pixel_sums())
        counts = self.cameras.split_pixels(np.repeat(n_extra, 3, axis=1))
        out = {}
        for name, image in images.items():
            n = counts[name]
            out[name] = (np.float32(n_mv) * image + extra[name]) / (np.float32(n_mv) + n)
        return out

    def nonfinite_count(self) -> int:
        return self.film.nonfinite_count()

    def summary(self) -> dict:
        unshared = int(self.pixels.sum())
        return {
            "pixels": unshared,
            "paths": int(self.stats.get("paths", 0)),
            "seconds": self.seconds,
            "extra_paths_per_pixel": float(self.total[self.pixels].mean()) if unshared else 0.0,
            "owed_at_the_end": self.owed,
        }
