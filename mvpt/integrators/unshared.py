"""More native paths where the multi-view method cannot share (multi-view, static passes).

A surface the method does not share (a delta lobe, a plugin it does not
know) or whose glossy lobe is so sharp that no other observer's view falls
in it gets, per native sample, one contribution: its own path.  At equal
time the multi-view method traces fewer paths per pixel than the independent
method, so there it is worse than the independent method by the ratio of
their costs per path (on a sharp glossy sphere, a few per cent of the
pixels can hold most of the multi-view method's variance).

So the *unshared pixels* U, those with a corner whose ray (lens centre, time
0; :func:`~mvpt.integrators.emitter_cv.iter_corner_grids`) meets such a surface
(a glossy one where :meth:`~mvpt.sharing.materials.MaterialTable.sharp_for_rig`
holds; :func:`unshared_pixels`), get e = (u - 1) spp more paths per pass than
the pass's spp, traced by the independent method into the pass's own film.
Two techniques then place film points: the pass's samples, density D(x) =
cover(x) (in units of the pass's spp; 1 but near a wide filter's film edge),
and the extra paths, density E(x) = e / spp on the squares of U (times
cover(x) in an edge band, below).  Every
contribution that lands at x, a native path's, a shifted one's or an extra
path's, takes the share of its technique, D / (D + E) or E / (D + E): the
multi-view weights sum to 1 over the views' native samples, and these split
that 1 with the extra path, so the image is unbiased whatever U and u are.
Within a tent or gaussian view's edge band D = cover(x), and the film
points of the first and last column (row) are drawn from the filter and
land on the other pixels of their group
(:meth:`~mvpt.camera.CameraArray.edge_groups`): U takes a group that holds
an unshared pixel whole (:func:`extra_pixels`), so E / D = e / spp wherever
E > 0 and every splat at a point of pixel p is divided by 1 + e_p / spp
(Chunk.extra_map, Film.splat).  With the box this is
(S_mv,q + S_extra,q) / (n_mv + n_extra,q) per pixel; with a wider filter the
share is that of the point, whichever pixels its splat reaches.

How many: the allocation that minimises variance x time gives a pixel
samples in proportion to sigma / sqrt(cost) (Neyman).  A shared pixel's
native sample brings about K contributions, so its variance per sample is
about sigma^2 / K at the multi-view method's cost c_mv per path; an unshared
one's is sigma^2 at the independent cost c_ind:

    u = sqrt(K c_mv / c_ind).

e is fixed before each pass (the pass's own splats divide by it): in time
mode from this render's measured seconds per path (c_mv: the last pass's
multi-view paths; c_ind: this estimator's earlier passes but the first, of
MIN_TIMED_LANES paths or more), the ratio never below DEFAULT_COST_RATIO
(an unshared pixel's highlight is noisier per path than a shared pixel, so
the equal-variance u is too small there: docs/tuning.md); until then and in
spp mode (reproducible) c_mv / c_ind = DEFAULT_COST_RATIO.  The counts
depend on timings, never on the estimator's random numbers.  The extra
paths' film points follow each pixel's own sequence, and where the main
paths' do (``vertex_strata``) so do their first vertex's light, bounce and
lobe samples: a sharp highlight's light samples are stratified over the
pixel's extra paths, not drawn at random.
"""

from __future__ import annotations

import math
import time

import drjit as dr
import mitsuba as mi
import numpy as np

from ..arrays import jit_array
from ..camera import CameraArray, whole_edge_groups
from ..film import Film
from ..sharing.materials import NONE, MaterialTable
from . import independent
from .context import Chunk, RenderContext
from .emitter_cv import iter_corner_grids, pixel_corners
from .frozen import traced
from .pathcore import PathSettings
from .sums import add_stats, prefixed, stats_counters
from .wavefront import chunk_seed, counted_samples, make_sampler

#: Chunk index of the per-render seed of this estimator's film sequence.
SEQUENCE_SEED = 0xE57A
#: c_mv / c_ind before any pass is measured, and in spp mode (about what a
#: glossy grid rig measures); the least one time mode takes.
DEFAULT_COST_RATIO = 2.0
#: Fewest extra paths in a pass whose time measures c_ind.
MIN_TIMED_LANES = 1 << 16
#: Time mode: the fewest extra paths a launch takes but the first (render_pass).
MIN_LAUNCH_LANES = 1 << 16
#: A deliberately broken estimator, for the test that must fail on it: the
#: pass's splats not divided by the extra paths' map (each pixel of U then
#: counts its extra paths as if they were all of its samples).
BROKEN_COUNTS = False
#: Another: the edge band's unshared pixels take extra paths each on its own,
#: not by whole groups (a drawn film point's E / D is then not its pixel's).
BROKEN_BAND_PIXELS = False


def unshared_pixels(
    scene: mi.Scene, cameras: CameraArray, materials: MaterialTable, alpha_limit: float
) -> np.ndarray:
    """Per global pixel: does a ray through one of its corners meet a surface
    that is not shared (NONE) or a glossy lobe too sharp for the rig
    (:meth:`~mvpt.sharing.materials.MaterialTable.sharp_for_rig`; the estimator
    leaves the sharpest of them out, ``too_sharp_to_share``)?"""

    def unshared(si: mi.SurfaceInteraction3f) -> tuple:
        mode, alpha = materials.lookup(si, True)
        sharp = materials.sharp_for_rig(mode, alpha, cameras.spread_at(si.p), alpha_limit)
        hit = si.is_valid() & ((mode == NONE) | sharp)
        return (dr.select(hit, 1.0, 0.0),)

    grids = iter_corner_grids(scene, cameras, unshared)
    return np.concatenate([(sum(pixel_corners(g[..., 0])) > 0).ravel() for _, g in grids])


def extra_pixels(pixels: np.ndarray, cameras: CameraArray) -> np.ndarray:
    """The pixels that take extra paths: the unshared ``pixels``, and in a
    tent or gaussian view's edge band every group that holds one, whole
    (module docstring; BROKEN_BAND_PIXELS: the band's unshared pixels alone)."""
    if BROKEN_BAND_PIXELS:
        return pixels.copy()
    return whole_edge_groups(pixels, cameras.edge_groups())


class UnsharedPaths:
    """Extra independent paths in the unshared pixels, splatted into the pass's
    own film (module docstring); a side estimator (mvpt.integrators.side)."""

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
        self.sequence = chunk_seed(seed, 0, SEQUENCE_SEED)
        self.seed = seed
        self.max_lanes = max_lanes
        self.sampler = make_sampler("independent", 1)
        self.launch = traced
        #: Where its paths add the emission seen directly (set by the renderer).
        self.emission_map: mi.Float | None = None
        self.observer_count = len(cameras.observers)
        #: Extra paths per global pixel so far (the next index in its film sequence).
        self.total = np.zeros(cameras.pixel_total, dtype=np.uint32)
        self.stats: dict = {}
        self.passes = 0
        self.seconds = 0.0
        #: Seconds per extra path (see render_pass); None: not measured yet.
        self.path_seconds: float | None = None
        #: Seconds per multi-view path of the last pass (time mode; None: not yet).
        self.mv_path_seconds: float | None = None
        #: The last count's c_mv / c_ind as measured (None: not yet) and its u.
        self.measured_ratio: float | None = None
        self.u: float | None = None
        #: The pass planned (plan): its film, extra paths per unshared pixel, map.
        self.film: Film | None = None
        self.planned = 0
        self.extra_map: mi.Float | None = None
        #: The spp and count the map was made for (a pass like the last one reuses it).
        self.map_key: tuple[int, int] | None = None

    # -- pass sums (mvpt.integrators.side) -------------------------------------------
    def sums(self) -> tuple[dict, dict, dict]:
        arrays = {"total": self.total.copy()}
        counters = {"passes": self.passes, "seconds": self.seconds}
        counters.update(prefixed("stats", stats_counters(self.stats)))
        state = {"path_seconds": self.path_seconds, "mv_path_seconds": self.mv_path_seconds}
        return arrays, counters, state

    def add_sums(self, arrays: dict, counters: dict, state: dict | None) -> None:
        self.total += arrays["total"]
        self.passes += counters["passes"]
        self.seconds += counters["seconds"]
        stats = {k[6:]: v for k, v in counters.items() if k.startswith("stats/")}
        add_stats(self.stats, stats)
        if state is not None:
            self.path_seconds = state["path_seconds"]
            self.mv_path_seconds = state["mv_path_seconds"]

    def zero_sums(self) -> None:
        self.total[:] = 0
        self.passes = 0
        self.seconds = 0.0
        add_stats(self.stats, stats_counters(self.stats), scale=0)

    def skip_pass(self, spp: int) -> None:
        n_extra = self.extra_count(spp, None)
        if n_extra > 0:
            self.total += np.where(self.pixels, np.uint32(n_extra), np.uint32(0))
            self.passes += 1

    def extra_count(self, spp: int, mv_path_seconds: float | None) -> int:
        """Extra paths per unshared pixel for a pass of ``spp`` multi-view
        samples per pixel, a multi-view path costing ``mv_path_seconds`` (None:
        spp mode): (u - 1) spp with u = sqrt(K c_mv / c_ind), c_mv / c_ind at
        least DEFAULT_COST_RATIO (module docstring)."""
        ratio = DEFAULT_COST_RATIO
        if mv_path_seconds is not None and self.path_seconds is not None:
            self.measured_ratio = mv_path_seconds / self.path_seconds
            ratio = max(ratio, self.measured_ratio)
        self.u = math.sqrt(self.observer_count * ratio)
        return max(0, round((self.u - 1.0) * spp))

    def plan(self, film: Film, spp: int, timed: bool) -> mi.Float:
        """Before a pass of ``spp`` into ``film``: its extra paths per unshared
        pixel, fixed from the costs measured so far (``timed``; else the
        default ratio), and the map every splat of the pass divides by,
        1 + e_p / spp (1 everywhere in a pass that takes none).  In time mode,
        after the first pass (its launch compiles the kernel), a pass of fewer
        than MIN_LAUNCH_LANES extra paths takes none: a launch has a fixed cost
        (tracing the path kernel) that a few thousand paths do not pay for."""
        n = self.extra_count(spp, self.mv_path_seconds if timed else None)
        if timed and self.passes > 0 and n * int(self.pixels.sum()) < MIN_LAUNCH_LANES:
            n = 0
        self.film, self.planned = film, n
        if self.map_key != (spp, n):
            # (A map of 1 where none: every pass of the render one kernel, the warm-up's.)
            e = 0 if BROKEN_COUNTS else n
            share = np.where(self.pixels, np.float32(1.0 + e / spp), np.float32(1.0))
            self.extra_map, self.map_key = jit_array(mi.Float, share), (spp, n)
        return self.extra_map

    def render_pass(self, spp: int, mv_seconds: float | None = None) -> None:
        """The planned extra paths into the pass's film, each splat divided by
        the pass's map (the pass's multi-view paths took ``mv_seconds``)."""
        if mv_seconds is not None:
            self.mv_path_seconds = mv_seconds / (spp * self.pixels.size)
        n_extra = self.planned
        if n_extra == 0:
            return
        t0 = time.perf_counter()
        counts = np.where(self.pixels, np.uint32(n_extra), np.uint32(0))
        lanes = int(counts.sum(dtype=np.int64))
        ctx = RenderContext(
            self.scene, self.cameras, self.path, self.stats, launch=self.launch,
            emission_map=self.emission_map,
        )  # fmt: skip
        for samples in counted_samples(
            self.cameras, self.sampler, counts, self.total, self.sequence,
            self.seed, self.passes, SEQUENCE_SEED + 1, self.max_lanes, self.vertex_strata,
        ):  # fmt: skip
            chunk = Chunk(self.film, self.sampler, samples, self.seed, extra_map=self.extra_map)
            independent.render_chunk(ctx, chunk)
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
        """The images as they are: its paths are in the pass's film."""
        return images

    def nonfinite_count(self) -> int:
        return 0  # (counted by the pass's film)

    def summary(self) -> dict:
        unshared = int(self.pixels.sum())
        return {
            "pixels": unshared,
            "paths": int(self.stats.get("paths", 0)),
            "seconds": self.seconds,
            "extra_paths_per_pixel": float(self.total[self.pixels].mean()) if unshared else 0.0,
            # Why that many: u = sqrt(K max(DEFAULT_COST_RATIO, c_mv / c_ind)), the last pass's.
            "u": self.u,
            "cost_ratio_measured": self.measured_ratio,
        }
