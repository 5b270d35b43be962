"""The emission seen directly, estimated on its own with camera rays only.

A pixel's value splits into two integrals over its footprint: the emission
of the first surface a camera ray meets, L_e(x_1 -> x_0), and the light it
reflects, L_r(x_1 -> x_0):

    I_q = int_q h(x) L_e(x_1(x) -> x_0) dx + int_q h(x) L_r(x_1(x) -> x_0) dx.

The paths of either method then estimate the second term only
(``PathSettings.emission_seen_directly = False``; the multi-view method then
shares no emission either), and this module the first: N(q) film points in
pixel q, each one ray cast and one emitter lookup, their sum divided by N(q)
(:meth:`SeenEmission.images`).  The two estimates are independent and each
is unbiased, so their sum is.

Why: on a light's border the first term is a discontinuous function of the
film point.  Its multi-view estimate is made of samples shifted in from other
views, whose number and place in a pixel are random: the few pixels that
the lights' borders cross can hold about half of either method's variance.

Where the film points go: the map is fixed by the scene, the cameras, the
pass sizes and the paths' time, never by this estimator's own random
numbers, so any map is unbiased as long as every pixel gets >= 1 point per
pass.  The *edge pixels*, those within one pixel of a pixel whose four
corners see emission that differs by more than EDGE_CONTRAST (rays through
the corners, lens centre, time 0, the environment seen where they leave the
scene: :func:`~mvpt.integrators.emitter_cv.iter_corner_grids`), and the pixels
of a light small enough on the film to slip between the corner rays
(:func:`small_light_pixels`: its bounding box projected), share the points
that fit in ``share`` of the time the pass's paths took (time mode, the
speed measured on the passes before, on the first pass the corner rays'),
or ``share`` times the pass's path samples (spp mode, reproducible): half
of them evenly, half in proportion to each pixel's contrast (the corners'
spread: a window's bar against the sky gets far more than a dim lamp's
border), and never fewer than the paths would have brought them (spp
times the views where the multi-view method shares: a shared point brings
one emission sample to every view that sees it).  The pixels a corner of which
sees an emitting surface (a light's inside) get as many as the paths had
(one camera ray each, each of weight 1: a multi-view path's share there
would bring its weight sum's noise).  The rest are left to the paths: the
pixels whose corners see no emission (most of a film), or the environment
only (a ray that leaves the scene is never shared, so the paths' estimate
there is this estimator's); their camera rays' own hits add their emission
there (:attr:`~mvpt.integrators.context.RenderContext.emission_map`, 1 at
the points of those pixels), as they would without this estimator (a light
or a sun that slips between the corners is no worse off; with one film
point a pass of this estimator instead, a sunlit gap in an interior made
the error 5x the paths' own).  So the two split the film's area: each point
x is this estimator's or the paths', by the pixel it lies in, and their sum
is unbiased.

A tent or gaussian observer's pixels within the filter's reach of the
film's edge (its edge band: the edge pixels' film points, drawn from the
filter, land anywhere there) come in groups
whose points mix (:meth:`~mvpt.camera.CameraArray.edge_groups`: each row's
and column's first and last pixels, the corners): a group that holds a pixel
to trace is traced whole on one count, its largest, the others are the
paths' (:func:`traced_pixels`).  Inside, film points
are uniform on each pixel's square, so a pass's density at x is m_p
cover(x), m_p the count of the pixel p that x lies in, and pixel q takes
the splat with n_q / m_p (Film.splat's ``tap_map``) so that :meth:`images`
divides by q's own count n_q: m_q where it traces, the paths' spp where it
leaves q to them (q then holds only what its neighbours' points splat into
it).  Each pixel's film points follow its own Sobol (0, 2)-sequence over
all the passes (:func:`~mvpt.integrators.wavefront.stratified_offsets`).
"""

from __future__ import annotations

import time

import drjit as dr
import mitsuba as mi
import numpy as np

from ..arrays import jit_array
from ..camera import CameraArray, level_edge_groups, whole_edge_groups
from ..film import Film
from .context import Chunk, RenderContext
from .emitter_cv import emitted, iter_corner_grids, largest, pixel_corners, smallest
from .frozen import traced
from .sums import prefixed
from .wavefront import chunk_seed, counted_samples, make_sampler

#: Chunk index of the per-render seed of this estimator's film sequence.
SEQUENCE_SEED = 0x5EE7
#: A pixel is an edge pixel where its corners' emission spreads over more than
#: this share of the brightest corner's: a border crosses it, a sky's smooth
#: gradient does not.
EDGE_CONTRAST = 0.05
#: A deliberately broken estimator, for the test that must fail on it: every
#: pixel divided by the number of passes, not of its film points.
BROKEN_DENSITY = False
#: Another: a wider filter's splats without the counts' ratio m_q / m_p.
BROKEN_TAP_MAP = False
#: Another: the paths add the emission seen directly nowhere (RenderContext.emission_map
#: all 0), so a light that slips between the corner rays is lost.
BROKEN_PATHS_MAP = False
#: Another: the corner rays see no environment where they leave the scene, so
#: a silhouette against the sky is no edge.
BROKEN_NO_SKY = False
#: Another: an edge band's groups traced with their pixels' own counts, not
#: one (a drawn film point's density is then not its pixel's count).
BROKEN_GROUP_COUNTS = False
#: Leave every wider filter's edge band to the paths (the estimator before it
#: traced bands; unbiased too, for comparisons).
BANDS_TO_PATHS = False
#: A light whose projected bounding box is at most this many pixels across in
#: its narrower direction may fall between the corner rays: its pixels are edge pixels too (0: the
#: corner rays only, a deliberately broken map for the test that must fail on it).
SMALL_LIGHT_PIXELS = 4.0
#: The old map, deliberately broken for the test that must fail on it: one
#: film point a pass in the pixels that are not edge pixels.
ONE_A_PASS_ELSEWHERE = False
#: Lens samples whose projections bound a point's over the whole lens: the
#: centre and the disk's four extremes (the film point is affine in the lens offset).
LENS_EXTREMES = ((0.5, 0.5), (0.0, 0.5), (1.0, 0.5), (0.5, 0.0), (0.5, 1.0))


def edge_pixels(scene: mi.Scene, cameras: CameraArray) -> np.ndarray:
    """Per global pixel: may a border of the emission seen directly cross it?"""
    return edge_weights(scene, cameras)[0] > 0


def edge_weights(scene: mi.Scene, cameras: CameraArray) -> tuple[np.ndarray, int, np.ndarray]:
    """(weights, rays traced, lit): per global pixel, the contrast of the emission
    seen across it, 0 where no border of it may cross the pixel; whether a
    corner of it sees an emitting surface (not the environment).

    The contrast is the largest spread (max - min, over the channels) of its
    four corners' emission, the environment's included, grown by one pixel
    (the largest of its 3 x 3 neighbours': a border that slips between two
    corners); an edge where it is over EDGE_CONTRAST of the brightest corner.
    A small light's pixels (:func:`small_light_pixels`) take the largest
    contrast of the render."""

    environment = not BROKEN_NO_SKY
    sky_or_light = emitted(scene, environment)

    def value(si: mi.SurfaceInteraction3f) -> tuple:
        """Le (the environment's included) and whether an emitting surface is hit."""
        le = sky_or_light(si)
        on = si.is_valid() & (si.emitter(scene) != None)  # noqa: E711 (Dr.Jit pointer comparison)
        return le.x, le.y, le.z, dr.select(on, 1.0, 0.0)

    weights, lit, rays = [], [], 0
    for _, grid in iter_corner_grids(scene, cameras, value):
        rays += grid.shape[0] * grid.shape[1]
        corners = pixel_corners(grid[..., :3])
        high, low = largest(corners), smallest(corners)
        spread = largest([high[..., c] - low[..., c] for c in range(3)])
        brightest = largest([high[..., c] for c in range(3)])
        spread = np.where(spread > EDGE_CONTRAST * brightest, spread, 0.0)
        weights.append(_max3(spread).ravel().astype(np.float32))
        lit.append((largest(pixel_corners(grid[..., 3])) > 0).ravel())
    weights = np.concatenate(weights)
    small = small_light_pixels(scene, cameras)
    weights[small] = np.maximum(weights[small], weights.max(initial=0.0) or 1.0)
    return weights, rays, np.concatenate(lit)


def traced_pixels(wanted: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """The pixels the estimator traces: the ``wanted`` ones (edges, lights'
    insides), and each group of a wider filter's edge band
    (:meth:`~mvpt.camera.CameraArray.edge_groups` labels) whole where it holds
    one of them, else none of it: a group's film points, drawn from the
    filter, land on any of its pixels, so it is traced on one count
    (level_edge_groups) or left to the paths.  (BANDS_TO_PATHS: every band the
    paths', whose few native samples then held most of a 100-view capture's
    variance where small lights lie at the films' borders.)"""
    if BANDS_TO_PATHS:
        return wanted & (groups < 0)
    return whole_edge_groups(wanted, groups)


def _max3(img: np.ndarray) -> np.ndarray:
    """The largest of each pixel's 3 x 3 neighbours (edges replicated)."""
    p = np.pad(img, 1, mode="edge")
    h, w = img.shape
    return largest([p[i : i + h, j : j + w] for i in range(3) for j in range(3)])


def small_light_pixels(scene: mi.Scene, cameras: CameraArray) -> np.ndarray:
    """Per global pixel: does the projected bounding box (grown by one pixel) of
    a light at most SMALL_LIGHT_PIXELS across (its narrower side) cover it?
    Occlusion is ignored (a hidden light only adds film points); a box reaching
    behind the camera is left to the corner rays (it is large on the film)."""
    flags = np.zeros(cameras.pixel_total, dtype=bool)
    boxes = [e.get_shape().bbox() for e in scene.emitters() if e.get_shape() is not None]
    if not boxes or SMALL_LIGHT_PIXELS <= 0:
        return flags
    corners = np.array(
        [[[b.min, b.max][(c >> i) & 1][i] for i in range(3)] for b in boxes for c in range(8)],
        dtype=np.float32,
    )  # (8 B, 3): the 8 corners of each box
    # One projection of every corner through every lens extreme into every view,
    # lanes ordered (observer, lens sample, box, corner).
    K, L, B = len(cameras.observers), len(LENS_EXTREMES), len(boxes)
    ks = np.repeat(np.arange(K, dtype=np.uint32), L * 8 * B)
    lens = np.tile(np.repeat(np.array(LENS_EXTREMES, dtype=np.float32), 8 * B, axis=0), (K, 1))
    points = np.tile(corners, (K * L, 1))
    points = mi.Point3f(*(jit_array(mi.Float, c) for c in points.T))
    lens = mi.Point2f(*(jit_array(mi.Float, c) for c in lens.T))
    proj = cameras.project(jit_array(mi.UInt32, ks), points, lens)
    near = np.repeat([o.near_clip for o in cameras.observers], L * 8 * B)
    fx, fy = proj.film.x.numpy(), proj.film.y.numpy()
    front = (proj.q_z.numpy() > near) & np.isfinite(fx) & np.isfinite(fy)
    # Per (observer, box): over its corners and lens samples.
    shape = (K, L, B, 8)
    fx, fy, front = fx.reshape(shape), fy.reshape(shape), front.reshape(shape)
    x0, x1 = fx.min(axis=(1, 3)), fx.max(axis=(1, 3))
    y0, y1 = fy.min(axis=(1, 3)), fy.max(axis=(1, 3))
    small = front.all(axis=(1, 3)) & (np.minimum(x1 - x0, y1 - y0) <= SMALL_LIGHT_PIXELS)
    offsets = np.concatenate([[0], np.cumsum([o.pixel_count for o in cameras.observers])])
    for k, b in zip(*np.nonzero(small), strict=True):
        obs = cameras.observers[k]
        view = flags[offsets[k] : offsets[k + 1]].reshape(obs.height, obs.width)
        c0, c1 = max(int(np.floor(x0[k, b])) - 1, 0), min(int(np.floor(x1[k, b])) + 2, obs.width)
        r0, r1 = max(int(np.floor(y0[k, b])) - 1, 0), min(int(np.floor(y1[k, b])) + 2, obs.height)
        view[r0:r1, c0:c1] = True
    return flags


class SeenEmission:
    """Accumulates the emission seen directly, in a film of its own (one bin per
    pixel); a side estimator (mvpt.integrators.side)."""

    key = "seen_emission"

    def __init__(
        self, scene: mi.Scene, cameras: CameraArray, share: float, seed: int, max_lanes: int,
        samples_per_path: int = 1,
    ):  # fmt: skip
        self.scene, self.cameras, self.share = scene, cameras, share
        #: Emission samples a pixel gets from each path sample where the paths
        #: estimate it: 1 (independent), the views (multi-view: a shared point
        #: brings one to every view that sees it). An edge pixel gets at least
        #: that many film points per path sample.
        self.samples_per_path = samples_per_path
        self.film = Film(cameras, sub_bins=False, weights=False)
        t0 = time.perf_counter()
        #: Per global pixel, its share of the edge film points (edge_weights; 0: not
        #: an edge), and whether a corner of it sees emission.
        self.weights, corner_rays, self.lit = edge_weights(scene, cameras)
        #: Per global pixel, its group of a wider filter's edge band (-1: none).
        self.groups = cameras.edge_groups()
        self.in_band = self.groups >= 0
        #: Per global pixel: traced here (see traced).
        self._traced = traced_pixels(self.edge | self.lit, self.groups)
        #: Seconds per ray of the corner rays (their compilation included): the
        #: first pass's speed, before one of its own is measured.
        self.prior_ray_seconds = (time.perf_counter() - t0) / max(corner_rays, 1)
        self.sequence = chunk_seed(seed, 0, SEQUENCE_SEED)
        self.seed = seed
        self.max_lanes = max_lanes
        self.sampler = make_sampler("independent", 1)  # lens samples
        self.launch = traced
        self.emission_map = None  # (the renderer's; this estimator traces the rest)
        # Every film point is splatted with weight 1 / cover(x) (density 1);
        # the image divides each pixel by all the film points it got (images()).
        #: Film points per global pixel so far (the next index in its sequence).
        self.total = np.zeros(cameras.pixel_total, dtype=np.uint32)
        self.passes = 0
        self.rays = 0
        self.seconds = 0.0
        #: Seconds per ray: the fastest pass after the first (which compiles).
        self.ray_seconds: float | None = None

    # -- pass sums (mvpt.integrators.side) -------------------------------------------
    def sums(self) -> tuple[dict, dict, dict]:
        arrays, counters = self.film.sums()
        arrays = {**prefixed("film", arrays), "total": self.total.copy()}
        counters = {**prefixed("film", counters), "passes": self.passes, "rays": self.rays}
        counters["seconds"] = self.seconds
        return arrays, counters, {"ray_seconds": self.ray_seconds}

    def add_sums(self, arrays: dict, counters: dict, state: dict | None) -> None:
        film = {k[5:]: v for k, v in arrays.items() if k.startswith("film/")}
        self.film.add_sums(film, {"spp": counters["film/spp"]})
        self.total += arrays["total"]
        self.passes += counters["passes"]
        self.rays += counters["rays"]
        self.seconds += counters["seconds"]
        if state is not None:
            self.ray_seconds = state["ray_seconds"]

    def zero_sums(self) -> None:
        self.film.zero()
        self.total[:] = 0
        self.passes = self.rays = 0
        self.seconds = 0.0

    def skip_pass(self, spp: int) -> None:
        self.total += self.pass_counts(spp, None)
        self.film.add_samples(1)
        self.passes += 1

    @property
    def edge(self) -> np.ndarray:
        """Per global pixel: is it an edge pixel?"""
        return self.weights > 0

    @property
    def traced(self) -> np.ndarray:
        """Per global pixel: does this estimator trace its film points (else the
        paths add its emission seen directly)?  Edge pixels and pixels a corner
        of which sees an emitting surface, and each group of a wider filter's
        edge band that holds one of them (:func:`traced_pixels`)."""
        if ONE_A_PASS_ELSEWHERE:
            return np.ones(self.weights.size, dtype=bool)
        return self._traced

    def paths_map(self) -> mi.Float:
        """RenderContext.emission_map: 1 where the paths add the emission seen directly."""
        left = ~self.traced & (not BROKEN_PATHS_MAP)
        return jit_array(mi.Float, left.astype(np.float32))

    def pass_counts(self, spp: int, path_seconds: float | None) -> np.ndarray:
        """Film points per global pixel of a pass (see :meth:`render_pass`):
        in the edge pixels :meth:`edge_count` on average, half of them spread
        evenly and half in proportion to each one's contrast (its weight),
        never fewer than ``spp`` times samples_per_path (what the paths would
        have brought them); ``spp`` elsewhere (the count a pixel left to the
        paths divides by: they are not traced there)."""
        edge = self.edge & self.traced
        mean = self.edge_count(spp, path_seconds)
        other = 1 if ONE_A_PASS_ELSEWHERE else max(1, spp)
        counts = np.full(self.weights.size, other, dtype=np.uint32)
        if edge.any():
            w = self.weights[edge]
            n = np.floor(mean * (1 + w / w.mean()) / 2)
            counts[edge] = np.maximum(n, max(1, spp) * self.samples_per_path).astype(np.uint32)
        if not BROKEN_GROUP_COUNTS:
            level_edge_groups(counts, self.groups)
        return counts

    def edge_count(self, spp: int, path_seconds: float | None = None) -> int:
        """Film points per edge pixel for a pass of ``spp`` path samples per
        pixel, on average, at least ``spp`` (:meth:`pass_counts` raises each
        edge pixel to spp times samples_per_path).  Time mode (the
        paths took ``path_seconds``): as many as fit in ``share`` of that time
        at the speed measured so far.  Otherwise (and on the first pass):
        ``share`` times the pass's path samples, spread over the edge pixels."""
        edges = max(1, int((self.edge & self.traced).sum()))
        if path_seconds is None:
            rays = self.share * spp * self.weights.size
        else:
            rays = self.share * path_seconds / (self.ray_seconds or self.prior_ray_seconds)
        return max(1, spp, int(rays / edges))

    def plan(self, film, spp: int, timed: bool) -> None:
        return None  # (a film of its own)

    def render_pass(self, spp: int, path_seconds: float | None = None) -> None:
        """Film points for a pass of ``spp`` path samples per pixel (that
        took ``path_seconds`` in time mode): :meth:`edge_count` in each edge
        pixel, ``spp`` in the other pixels it traces (:attr:`traced`), as many
        as the paths would have had there, none in the pixels left to the paths."""
        t0 = time.perf_counter()
        counts = self.pass_counts(spp, path_seconds)
        traced = np.where(self.traced, counts, np.uint32(0))
        lanes = int(traced.sum(dtype=np.int64))
        ctx = RenderContext(self.scene, self.cameras, None)
        tap_map = jit_array(mi.Float, counts.astype(np.float32)) if self.in_band.any() else None
        for s in counted_samples(
            self.cameras, self.sampler, traced, self.total, self.sequence,
            self.seed, self.passes, SEQUENCE_SEED + 1, self.max_lanes,
        ):  # fmt: skip
            chunk = Chunk(self.film, self.sampler, s, self.seed, density_map=tap_map)
            self.launch(_trace_chunk, ctx, chunk)
            # Wait for the kernel (it runs asynchronously): the time budget
            # must see it, and the += of the totals below must not race with it.
            dr.sync_thread()
        self.film.add_samples(1)  # (not the divisor: see images())
        self.total += counts
        seconds = time.perf_counter() - t0
        if self.passes > 0:  # the fastest pass: the others compiled (a new loop length)
            per_ray = seconds / max(lanes, 1)
            self.ray_seconds = min(per_ray, self.ray_seconds or per_ray)
        self.passes += 1
        self.rays += lanes
        self.seconds += seconds

    def images(self) -> dict[str, np.ndarray]:
        """Per observer: each pixel's sum over all its film points divided by
        their number N(q).  Each point is uniform over the pixel (the random
        shift of its sequence) and N(q) is fixed by the map, never by the
        points, so the mean is unbiased whatever the passes' sizes.  (Dividing
        each pass by its own count and averaging the passes is unbiased too,
        but weights a small first pass like a large one: far more variance.)"""
        total = np.maximum(self.total, 1).astype(np.float32)
        if BROKEN_DENSITY:
            total = np.full_like(total, max(self.passes, 1))
        return self.cameras.split_pixels(self.film.pixel_sums() / total[:, None])

    def add_to(self, images: dict[str, np.ndarray], n: float) -> dict[str, np.ndarray]:
        """The paths' images (the light reflected) plus the emission seen directly."""
        for name, image in self.images().items():
            images[name] = images[name] + image
        return images

    def nonfinite_count(self) -> int:
        return self.film.nonfinite_count()

    def summary(self) -> dict:
        edge, other = self.edge & self.traced, self.traced & ~self.edge
        return {
            "rays": self.rays,
            "seconds": self.seconds,
            "edge_pixels": int(edge.sum()),  # (those it traces)
            "edge_film_points_per_pixel": float(self.total[edge].mean()) if edge.any() else 0.0,
            # The other pixels it traces: a light's inside, a traced edge band's.
            "other_traced_pixels": int(other.sum()),
            "other_film_points_per_pixel": float(self.total[other].mean()) if other.any() else 0.0,
            # Where the paths add the emission seen directly.
            "pixels_left_to_paths": int((~self.traced).sum()),
            # Pixels of wider filters' edge bands traced (in groups of one count), of all theirs.
            "band_pixels_traced": int((self.traced & self.in_band).sum()),
            "band_pixels": int(self.in_band.sum()),
        }


def _trace_chunk(ctx: RenderContext, chunk: Chunk) -> None:
    """The emission seen by one chunk's film points, splatted (one kernel)."""
    s, film, scene = chunk.samples, chunk.film, ctx.scene
    ray = ctx.cameras.sample_ray(s.observer, s.film, s.lens, 0.0)
    si = scene.ray_intersect(ray, mi.RayFlags.All, coherent=True)
    # (Where the ray leaves the scene: the environment emitter, if any.)
    Le = si.emitter(scene).eval(si)
    # A wider filter's point at x of pixel p: pass density m_p cover(x); pixel q
    # takes it with m_q / m_p, so that the image divides by q's own count.
    tap_map = None if BROKEN_TAP_MAP else chunk.density_map
    film.splat(s.observer, s.film, Le, 1.0 / film.coverage(s.observer, s.film), tap_map=tap_map)
    chunk.evaluate()
