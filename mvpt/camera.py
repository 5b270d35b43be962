"""Observers packed into Dr.Jit arrays: primary rays, projection, film Jacobians.

Mitsuba's ``perspective`` / ``thinlens`` sensors written out, so that every
observer of a job is evaluated in one kernel (the observer index is a per-lane
value; its parameters are gathered from arrays).  Camera frame as Mitsuba's
``look_at``: x = left, y = up, z = forward.  Film point ``(fx, fy)`` in pixels
maps to ``(a, b, 1)`` on the plane z = 1, with ``a = (1 - 2 fx / W) tan(fov_x / 2)``
and ``b = (1 - 2 fy / H) tan(fov_x / 2) / aspect``, plus ``(s_x, s_y)`` for an
off-axis observer (principal point off the film centre,
:meth:`~mvpt.observers.Observer.axis_shift`: a translation of the film, which
leaves the film Jacobian as it is); a thin lens of radius R and
focus distance F starts the ray at ``L = R * disk(u)`` (Shirley's concentric
map of the canonical aperture sample u) through ``F * (a, b, 1)``.  Rays weigh
1, so a pixel is the plain average of its samples.

The projection (:meth:`CameraArray.project`, the multi-view shift) and the film
Jacobian ``g = s^2 |q| |cos_y| / q_z^3`` (:meth:`CameraArray.film_density`) are
derived in docs/derivations.md and checked by finite differences in
tests/test_camera.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np

from .arrays import jit_array
from .errors import MvptError
from .filters import GAUSSIAN, FilterKinds, LaneFilter
from .filters import code as filter_code
from .observers import GAUSSIAN_STDDEV, Observer


@dataclass
class Projection:
    """Where a world point lands on observer films (per lane)."""

    film: mi.Point2f  # film position in pixels
    lens_point: mi.Point3f  # world-space lens point L_k
    direction: mi.Vector3f  # unit vector from y towards L_k (world)
    distance: mi.Float  # |y - L_k|
    q_z: mi.Float  # depth of y along the optical axis, from L_k
    valid: mi.Bool  # in front (beyond the near clip) and inside the film
    scale2: mi.Float  # s^2 = (W / (2 tan(fov_x/2)))^2


@dataclass
class CameraParams:
    """One observer's parameters per lane (:meth:`CameraArray.params`)."""

    left: mi.Vector3f
    up: mi.Vector3f
    forward: mi.Vector3f
    origin: mi.Point3f
    tan_x: mi.Float
    aspect: mi.Float
    focus: mi.Float
    near: mi.Float
    width: mi.Float
    height: mi.Float
    radius: mi.Float
    #: Off-axis observers: where the film centre's ray crosses z = 1 (x left, y up);
    #: None when no observer of the array is shifted.
    shift: mi.Point2f | None = None


#: 4-float packets per observer in CameraArray's packed record; one more,
#: (s_x, s_y, 0, 0), where some observer is off-axis (CameraArray.shifted).
RECORD_PACKETS = 5


class CameraArray:
    """All observers of a job as Dr.Jit arrays of length K (one entry each).

    The parameters a kernel needs per lane are also packed into one record
    per observer, read with 4-float packet gathers (:meth:`params`): the shift
    reads them for every pair lane, and a packet gather costs far less than
    four one-float gathers (timings in docs/tuning.md).
    """

    def __init__(self, observers: list[Observer]):
        self.observers = list(observers)
        K = len(observers)
        self.count = K
        left, up, fwd, org = (np.zeros((K, 3)) for _ in range(4))
        for i, o in enumerate(observers):
            r, u, f = o.basis()
            left[i], up[i], fwd[i], org[i] = -r, u, f, o.origin
        tan_x = np.array([math.tan(math.radians(o.fov) / 2) for o in observers])
        width = np.array([o.width for o in observers], dtype=np.uint32)
        height = np.array([o.height for o in observers], dtype=np.uint32)
        pixels = width.astype(np.int64) * height
        offsets = np.concatenate([[0], np.cumsum(pixels)[:-1]]).astype(np.uint32)
        self.pixel_offsets_host = offsets
        self.pixel_total = int(pixels.sum())

        self.width = jit_array(mi.UInt32, width)
        self.height = jit_array(mi.UInt32, height)
        self.pixel_offset = jit_array(mi.UInt32, offsets)
        self.t0 = mi.Float([o.t0 for o in observers])
        self.t1 = mi.Float([o.t1 for o in observers])
        self.has_lens = any(o.is_thin_lens for o in observers)
        #: The pixel filters the kernels need (mvpt.filters); per observer,
        #: whether its filter reaches beyond its pixel (any but box).
        self.filters = FilterKinds.of(observers)
        self.wide = mi.Bool([o.pixel_filter != "box" for o in observers])
        #: The gaussian observers' stddev, where they do not share one.
        self.filter_stddev = None
        if GAUSSIAN in self.filters.wide and self.filters.stddev is None:
            self.filter_stddev = mi.Float([o.filter_stddev for o in observers])
        #: The lens and film parameters per observer, packed (:meth:`params`).
        shifts = np.array([o.axis_shift() for o in observers], dtype=np.float64).reshape(K, 2)
        #: Whether some observer is off-axis; centred rigs keep the five-packet
        #: record and the code without the shift (the same kernels and numbers).
        self.shifted = bool(np.any(shifts != 0.0))
        self.record_packets = RECORD_PACKETS + int(self.shifted)
        record = np.zeros((K, self.record_packets, 4), dtype=np.float32)
        record[:, 0, :3], record[:, 0, 3] = left, tan_x
        record[:, 1, :3], record[:, 1, 3] = up, width / height
        record[:, 2, :3] = fwd
        record[:, 2, 3] = [o.focus_distance if o.is_thin_lens else 1.0 for o in observers]
        record[:, 3, :3], record[:, 3, 3] = org, [o.near_clip for o in observers]
        record[:, 4, 0], record[:, 4, 1] = width, height
        record[:, 4, 2] = [o.aperture_radius for o in observers]
        if self.shifted:
            record[:, 5, :2] = shifts
        self.record = jit_array(mi.Float, record.ravel())
        #: (width, height, first global pixel, filter code) per observer, packed likewise.
        codes = np.array([filter_code(o) for o in observers], dtype=np.uint32)
        film = np.stack([width, height, offsets, codes], axis=1)
        self.film_record = jit_array(mi.UInt32, film.astype(np.uint32).ravel())
        # The rig's centre c, radius r (farthest camera from c) and smallest
        # spacing s (between a camera and its nearest neighbour), for spread_at.
        centre = org.mean(axis=0)
        spacing = np.linalg.norm(org[:, None, :] - org[None, :, :], axis=-1)
        np.fill_diagonal(spacing, np.inf)
        rig = [*centre, np.linalg.norm(org - centre, axis=1).max(), min(spacing.min(), 1e30)]
        self.rig = jit_array(mi.Float, np.array(rig, dtype=np.float32))
        self._edge_groups: np.ndarray | None = None

    def split_pixels(self, data: np.ndarray) -> dict[str, np.ndarray]:
        """Per observer name: its rows of a (pixel_total, C) host array as (H, W, C)."""
        out = {}
        for obs, off in zip(self.observers, self.pixel_offsets_host, strict=True):
            n = obs.width * obs.height
            out[obs.name] = data[int(off) : int(off) + n].reshape(obs.height, obs.width, -1)
        return out

    def edge_groups(self) -> np.ndarray:
        """Per global pixel, its group of the edge bands, -1 outside them.

        A wider filter's edge band: its pixels within the filter's reach of the
        film's edge (:func:`band_width`), where the edge pixels' film points,
        drawn from the filter, land.  Its groups, per wider-filter observer:
        the first and the last b pixels of each row and of each column, and
        the four b x b corners (a film under 2 b pixels across is one group).
        A pixel in the film's first or last column draws its points' x from
        the filter, its y uniform on its row (LaneFilter.offset), so its
        points land in its row's first b pixels only: a pass whose counts
        vary gives each group one count, and its density at x is still the
        count of x's pixel times the cover.  Box observers: none.  Labels are
        unique over all the observers; computed once (read-only)."""
        if self._edge_groups is None:
            self._edge_groups = self._make_edge_groups()
        return self._edge_groups

    def _make_edge_groups(self) -> np.ndarray:
        labels = np.full(self.pixel_total, -1, dtype=np.int32)
        n = 0
        for k, obs in enumerate(self.observers):
            if obs.pixel_filter == "box":
                continue
            w, h, b = obs.width, obs.height, band_width(obs)
            local = np.full((h, w), -1, dtype=np.int32)
            if w < 2 * b or h < 2 * b:
                local.ravel()[edge_band_local(obs)] = n
                n += 1
            else:
                for ys in (slice(0, b), slice(h - b, h)):  # the corners
                    for xs in (slice(0, b), slice(w - b, w)):
                        local[ys, xs] = n
                        n += 1
                rows, cols = h - 2 * b, w - 2 * b
                for xs in (slice(0, b), slice(w - b, w)):  # each row's ends
                    local[b : h - b, xs] = (n + np.arange(rows))[:, None]
                    n += rows
                for ys in (slice(0, b), slice(h - b, h)):  # each column's ends
                    local[ys, b : w - b] = (n + np.arange(cols))[None, :]
                    n += cols
            offset = int(self.pixel_offsets_host[k])
            labels[offset : offset + obs.pixel_count] = local.ravel()
        labels.setflags(write=False)
        return labels

    # -- helpers -----------------------------------------------------------
    def params(self, k: mi.UInt32) -> CameraParams:
        """Observer k's parameters per lane, in five packet gathers (six off-axis)."""
        base = k * self.record_packets
        a, b, c, d, e = (dr.gather(mi.Vector4f, self.record, base + i) for i in range(5))
        shift = None
        if self.shifted:
            f = dr.gather(mi.Vector4f, self.record, base + 5)
            shift = mi.Point2f(f.x, f.y)
        return CameraParams(
            left=mi.Vector3f(a.x, a.y, a.z),
            up=mi.Vector3f(b.x, b.y, b.z),
            forward=mi.Vector3f(c.x, c.y, c.z),
            origin=mi.Point3f(d.x, d.y, d.z),
            tan_x=a.w,
            aspect=b.w,
            focus=c.w,
            near=d.w,
            width=e.x,
            height=e.y,
            radius=e.z,
            shift=shift,
        )

    def spread_at(self, p: mi.Point3f) -> mi.Float:
        """A lower bound on the angle under which p sees any camera and its
        nearest neighbour, a function of p alone: s / (|p - c| + r) <= s / |p - o_k|
        for every camera k (|p - o_k| <= |p - c| + r).  (The rig's numbers are
        read from an array: one kernel for every rig.)"""
        centre = mi.Point3f(*(dr.gather(mi.Float, self.rig, i) for i in range(3)))
        radius, spacing = dr.gather(mi.Float, self.rig, 3), dr.gather(mi.Float, self.rig, 4)
        return spacing / (dr.norm(p - centre) + radius)

    def film_params(self, k: mi.UInt32) -> mi.Vector4u:
        """(width, height, first global pixel, filter code) of observer k, one packet
        gather (the code: :func:`mvpt.filters.code`, 0 for box)."""
        return dr.gather(mi.Vector4u, self.film_record, k)

    def lane_filter(self, k: mi.UInt32, code: mi.UInt32) -> LaneFilter:
        """The pixel filter of observer k per lane (``code``: its film_params()[3])."""
        if self.filter_stddev is not None:
            stddev = dr.gather(mi.Float, self.filter_stddev, k)
        else:  # one stddev (or no gaussian): a literal
            stddev = self.filters.stddev or GAUSSIAN_STDDEV
        return LaneFilter(self.filters, code, stddev)

    def film_offset(self, k: mi.UInt32, u: mi.Point2f, x: mi.UInt32, y: mi.UInt32) -> mi.Point2f:
        """Film sample of pixel (x, y) relative to its corner from a canonical 2D
        sample: uniform in the pixel, but in the film's outer columns and rows
        of a wider filter than the box the pixel centre plus an offset drawn
        from the filter (:meth:`mvpt.filters.LaneFilter.offset`)."""
        if not self.filters.any:
            return mi.Point2f(u)
        w, h, _, code = self.film_params(k)  # (width, height, first pixel, filter code)
        edge = ((x == 0) | (x + 1 == w), (y == 0) | (y + 1 == h))
        return dr.select(code != 0, self.lane_filter(k, code).offset(u, edge), u)

    def lens_offset(self, k: mi.UInt32, lens_u: mi.Point2f) -> mi.Point2f:
        """Lens point in the camera frame (x, y; z = 0): R_k * concentric_disk(u)."""
        if not self.has_lens:
            return mi.Point2f(0.0)
        return mi.warp.square_to_uniform_disk_concentric(lens_u) * self.params(k).radius

    def pixel_of(self, global_pixel: mi.UInt32):
        """(observer index, x, y) of a global pixel index (observers' pixels concatenated)."""
        offsets = self.pixel_offset
        k = dr.binary_search(
            0, self.count, lambda i: dr.gather(mi.UInt32, offsets, i) <= global_pixel
        )
        k = mi.UInt32(dr.maximum(k, 1) - 1)
        local = global_pixel - dr.gather(mi.UInt32, offsets, k)
        # max(w, 1): the LLVM backend also divides on the padding lanes of a partial
        # SIMD packet, where the gathered w is 0 (SIGFPE otherwise).
        w = dr.maximum(dr.gather(mi.UInt32, self.width, k), 1)
        y = local // w
        x = local - y * w
        return k, x, y

    # -- primary rays ----------------------------------------------------
    def sample_ray(self, k: mi.UInt32, film: mi.Point2f, lens_u: mi.Point2f, time=0.0):
        """Primary ray of observer k through film position ``film`` (pixels)."""
        c = self.params(k)
        left, up, fwd, org = c.left, c.up, c.forward, c.origin
        tan_x, aspect, w, h, focus = c.tan_x, c.aspect, c.width, c.height, c.focus
        a = (1.0 - 2.0 * film.x / w) * tan_x
        b = (1.0 - 2.0 * film.y / h) * tan_x / aspect
        if self.shifted:  # off-axis: the film translated by (s_x, s_y) on z = 1
            a, b = a + c.shift.x, b + c.shift.y
        lens = self.lens_offset(k, lens_u)
        # Local direction from the lens point to the focus point F (a, b, 1).
        d_local = dr.normalize(mi.Vector3f(a * focus - lens.x, b * focus - lens.y, focus))
        o = org + left * lens.x + up * lens.y
        d = left * d_local.x + up * d_local.y + fwd * d_local.z
        near_t = c.near / d_local.z
        ray = mi.Ray3f(o + d * near_t, d, time=dr.opaque(mi.Float, time))
        return ray

    # -- projection ------------------------------------------------------
    def project(self, k: mi.UInt32, y: mi.Point3f, lens_u: mi.Point2f) -> Projection:
        """Film point of y seen by observer k through lens sample u (the shift)."""
        c = self.params(k)
        left, up, fwd, org = c.left, c.up, c.forward, c.origin
        tan_x, aspect, w, h, focus = c.tan_x, c.aspect, c.width, c.height, c.focus
        lens = self.lens_offset(k, lens_u)
        rel = y - org
        # q = y_local - L (camera frame)
        q = mi.Vector3f(dr.dot(rel, left) - lens.x, dr.dot(rel, up) - lens.y, dr.dot(rel, fwd))
        inv_qz = dr.rcp(q.z)
        # Point on the focus plane, divided by F: (L + q F / q_z).xy / F
        a = lens.x / focus + q.x * inv_qz
        b = lens.y / focus + q.y * inv_qz
        if self.shifted:  # off-axis: film centre at (s_x, s_y) on z = 1
            a, b = a - c.shift.x, b - c.shift.y
        fx = 0.5 * w * (1.0 - a / tan_x)
        fy = 0.5 * h * (1.0 - b * aspect / tan_x)
        dist = dr.norm(q)
        # Primary rays start on the plane z = near_clip of the camera frame.
        in_front = q.z > c.near
        # Native film samples cover [-m, W + m): m = 0 (box), the filter's margin
        # beyond the edge otherwise (1/2 for the tent; Observer.film_margin).
        m = 0.0
        if self.filters.any:
            code = self.film_params(k)[3]
            m = dr.select(code != 0, self.lane_filter(k, code).margin(), 0.0)
        inside = (fx >= -m) & (fx < w + m) & (fy >= -m) & (fy < h + m)
        lens_world = org + left * lens.x + up * lens.y
        direction = (lens_world - y) / dist
        s = 0.5 * w / tan_x
        return Projection(
            film=mi.Point2f(fx, fy),
            lens_point=lens_world,
            direction=direction,
            distance=dist,
            q_z=q.z,
            valid=in_front & inside & dr.isfinite(fx) & dr.isfinite(fy),
            scale2=s * s,
        )

    @staticmethod
    def film_density(proj: Projection, normal: mi.Vector3f) -> mi.Float:
        """g = |d film / d A_y| = s^2 |q| |cos_y| / q_z^3 (pixels^2 per unit area)."""
        cos_y = dr.abs(dr.dot(normal, proj.direction))
        return proj.scale2 * proj.distance * cos_y / (proj.q_z * proj.q_z * proj.q_z)


def band_width(obs) -> int:
    """How many pixels from each edge of a wider filter's film its edge band
    spans (pixels 0 .. b - 1): those whose centres lie within the filter's
    reach of the first column's film points."""
    return int(np.floor(0.5 + obs.filter_radius)) + 1


def edge_band_local(obs) -> np.ndarray:
    """One observer's edge band (:meth:`CameraArray.edge_groups`), as indices into its own film."""
    b = band_width(obs)
    y, x = np.mgrid[: obs.height, : obs.width]
    band = (x < b) | (y < b) | (x >= obs.width - b) | (y >= obs.height - b)
    return np.flatnonzero(band)


def whole_edge_groups(wanted: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """The ``wanted`` pixels off the edge bands, and every edge group
    (:meth:`CameraArray.edge_groups` labels) that holds a wanted pixel, whole:
    a group's film points land on any of its pixels, so an estimator whose
    counts vary takes a group on one count or not at all."""
    inside = labels >= 0
    out = wanted & ~inside
    if inside.any():
        hit = np.zeros(int(labels.max()) + 1, dtype=bool)
        hit[labels[inside & wanted]] = True
        out[inside] = hit[labels[inside]]
    return out


def level_edge_groups(counts: np.ndarray, labels: np.ndarray) -> None:
    """In place: each edge group's pixels (:meth:`CameraArray.edge_groups`
    labels) on the largest count among them."""
    inside = labels >= 0
    if inside.any():
        top = np.zeros(int(labels.max()) + 1, dtype=counts.dtype)
        np.maximum.at(top, labels[inside], counts[inside])
        counts[inside] = top[labels[inside]]


def sensor_dict(obs: Observer, spp: int = 16, sampler: str = "independent") -> dict:
    """A Mitsuba sensor dict for ``obs`` (same camera and pixel filter), for comparisons
    with Mitsuba's ``path``.

    An off-axis perspective camera gets Mitsuba's ``principal_point_offset_x/y``:
    fractions of the film's width and height added to the film sample before it
    is mapped to a ray, so the optical axis meets the film at ``(1/2 - offset)``
    of its size: ``offset = 1/2 - p / size``.  Mitsuba's ``thinlens`` has no
    such offset (MvptError).
    """
    d = {
        "type": "thinlens" if obs.is_thin_lens else "perspective",
        "fov": obs.fov,
        "fov_axis": "x",
        "near_clip": obs.near_clip,
        "far_clip": 1e4,
        "to_world": mi.ScalarTransform4f().look_at(
            origin=list(obs.origin), target=list(obs.target), up=list(obs.up)
        ),
        "film": {
            "type": "hdrfilm",
            "width": obs.width,
            "height": obs.height,
            "rfilter": {"type": "box"},
            "pixel_format": "rgb",
        },
        "sampler": {"type": sampler, "sample_count": spp},
    }
    if obs.pixel_filter != "box":  # the same filter and border rule (mvpt.filters)
        d["film"]["rfilter"] = {"type": obs.pixel_filter}
        if obs.pixel_filter == "gaussian":
            d["film"]["rfilter"]["stddev"] = obs.filter_stddev
        d["film"]["sample_border"] = obs.sample_border
    if obs.is_thin_lens:
        d["aperture_radius"] = obs.aperture_radius
        d["focus_distance"] = obs.focus_distance
    if obs.principal_point is not None:
        if obs.is_thin_lens:
            raise MvptError(
                f"observer {obs.name!r}: Mitsuba's thinlens sensor has no principal point "
                "offset; compare off-axis views with a pinhole (aperture_radius = 0)",
                key="principal_point",
            )
        px, py = obs.principal_point
        d["principal_point_offset_x"] = 0.5 - px / obs.width
        d["principal_point_offset_y"] = 0.5 - py / obs.height
    return d
