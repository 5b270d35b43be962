"""The shift of a prefix to every observer, and the cheap tests (pair lanes).

The observers that take part in a chunk are its *members* (all observers for
a static scene; those whose shutter is open at the chunk's time in motion
passes), M of them.  A pair lane (:mod:`mvpt.sharing.pairs`) holds one
prefix (native observer l, hit y, lens sample u) seen by one member k.
The shift keeps y, the time and the canonical
lens sample u, and moves the film point to where the ray from k's lens point
through y lands on k's film (:meth:`CameraArray.project`).  Cheap tests: y in
front of k, inside k's film, on the same side of the surface as l's lens
point.  The native pair (k = l) always passes and keeps l's own film point.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np

from ..arrays import jit_array
from ..camera import CameraArray, Projection
from .pairs import PairLanes

#: A deliberately broken visibility test, for the test that must fail on it: the
#: ray shortened by Mitsuba's relative ShadowEpsilon, which lets k see y through
#: the foot of an occluder standing on y's surface.
BROKEN_SHORTENED = False


@dataclass(frozen=True)
class Members:
    """The observers sharing paths in one chunk: ``ids[i]`` for slot i < count
    (``observer``: the same as an array); ``slot[k]`` is the slot of observer k
    (``count`` for non-members)."""

    ids: tuple[int, ...]
    slot: mi.UInt32
    observer: mi.UInt32

    @property
    def count(self) -> int:
        return len(self.ids)

    @staticmethod
    def of(member_mask: np.ndarray) -> Members:
        ids = np.flatnonzero(member_mask).astype(np.uint32)
        slot = np.full(len(member_mask), len(ids), dtype=np.uint32)
        slot[ids] = np.arange(len(ids), dtype=np.uint32)
        return Members(
            ids=tuple(map(int, ids)),
            slot=jit_array(mi.UInt32, slot),
            observer=jit_array(mi.UInt32, ids),
        )


@dataclass
class PairShift:
    si: mi.SurfaceInteraction3f  # the prefix's hit, with wi set to k's view direction
    film: mi.Point2f  # k's film point
    g: mi.Float  # film density g_k = |d x_k / d A_y|
    native: mi.Bool  # k == l
    lane: mi.UInt32 | None  # the chunk lane of the pair's prefix (None: the lane's own)
    candidate: mi.Bool  # passed the cheap tests (always true for the native pair)
    lens_point: mi.Point3f  # k's lens point
    near_point: mi.Point3f  # where the segment y -> lens point crosses k's near plane


def native_side(si: mi.SurfaceInteraction3f) -> mi.Vector3f:
    """n': y's geometric normal on the side its native observer sees (``si.wi``),
    0 where that observer sees y edge-on (no other observer passes then)."""
    c = dr.dot(si.n, si.to_world(si.wi))
    return dr.select(c > 0, si.n, dr.select(c < 0, -si.n, 0.0))


def cheap_tests(proj: Projection, n_side: mi.Vector3f, is_native: mi.Bool) -> mi.Bool:
    """The native pair, or y in front of k's near plane, on k's film and k's
    lens point on the native observer's side: n' . (L_k - y) > 0."""
    return is_native | (proj.valid & (dr.dot(n_side, proj.direction) > 0))


@dataclass
class PrefixRecord:
    """What the cheap tests read of each of a chunk's shareable prefixes (Q
    lanes), packed: y and lens u.x, n' and u.y (two 4-float packets, read
    with packet gathers by every pair lane), and the native observer."""

    packed: mi.Float
    native: mi.UInt32
    n_side: mi.Vector3f

    @staticmethod
    def of(si_q: mi.SurfaceInteraction3f, lens_q: mi.Point2f, native_q: mi.UInt32):
        n_side = native_side(si_q)
        Q = dr.width(native_q)
        packed = dr.zeros(mi.Float, 8 * Q)
        base = dr.arange(mi.UInt32, Q) * 8
        for i, v in enumerate((*si_q.p, lens_q.x, *n_side, lens_q.y)):
            dr.scatter(packed, v, base + i)
        dr.eval(packed, native_q, n_side)
        return PrefixRecord(packed, mi.UInt32(native_q), n_side)

    def pair_tests(self, cameras: CameraArray, p: mi.UInt32, k: mi.UInt32) -> mi.Bool:
        """:func:`cheap_tests` of prefix p to observer k, per pair lane: the
        values :func:`shift_to` computes them from, read with three gathers."""
        a = dr.gather(mi.Vector4f, self.packed, 2 * p)
        b = dr.gather(mi.Vector4f, self.packed, 2 * p + 1)
        proj = cameras.project(k, mi.Point3f(a.x, a.y, a.z), mi.Point2f(a.w, b.w))
        is_native = k == dr.gather(mi.UInt32, self.native, p)
        return cheap_tests(proj, mi.Vector3f(b.x, b.y, b.z), is_native)


def shift_pairs(
    cameras: CameraArray,
    si: mi.SurfaceInteraction3f,
    native: mi.UInt32,
    native_film: mi.Point2f,
    lens: mi.Point2f,
    pairs: PairLanes,
    lanes: mi.UInt32,
    record: PrefixRecord,
) -> PairShift:
    """The shift of every pair lane's prefix to its observer.

    Prefix q is entry ``lanes[q]`` of the arrays given (the chunk's shareable
    prefixes), gathered straight from the chunk's arrays (a gathered copy
    would take a kernel per field); n' from ``record`` (the values the
    compaction's cheap tests used).
    """
    lane = dr.gather(mi.UInt32, lanes, pairs.p)
    return shift_to(
        cameras,
        dr.gather(mi.SurfaceInteraction3f, si, lane),
        dr.gather(mi.UInt32, native, lane),
        dr.gather(mi.Point2f, native_film, lane),
        dr.gather(mi.Point2f, lens, lane),
        pairs.k,
        lane,
        dr.gather(type(record.n_side), record.n_side, pairs.p),
    )


def shift_to(
    cameras: CameraArray,
    si: mi.SurfaceInteraction3f,
    native: mi.UInt32,
    native_film: mi.Point2f,
    lens: mi.Point2f,
    k: mi.UInt32,
    lane: mi.UInt32 | None,
    n_side: mi.Vector3f | None = None,
) -> PairShift:
    """The shift of each lane's prefix (hit ``si``, native observer and film
    point, lens sample) to observer ``k``, and its cheap tests: per pair lane
    (:func:`shift_pairs`) or per prefix lane, one member at a time
    (:mod:`mvpt.integrators.fused`).  ``n_side``: :func:`native_side` of
    ``si``, where it is at hand.  ``si`` is copied, not changed."""
    si_k = mi.SurfaceInteraction3f(si)
    wi_native = mi.Vector3f(si_k.wi)
    is_native = k == native
    proj = cameras.project(k, si_k.p, lens)
    if n_side is None:
        n_side = native_side(si_k)
    candidate = cheap_tests(proj, n_side, is_native)
    g = CameraArray.film_density(proj, si_k.n)
    si_k.wi = dr.select(is_native, wi_native, si_k.to_local(proj.direction))
    film = dr.select(is_native, native_film, proj.film)
    near = cameras.params(k).near
    near_point = proj.lens_point + (si_k.p - proj.lens_point) * (near / proj.q_z)
    return PairShift(
        si=si_k,
        film=film,
        g=g,
        native=is_native,
        lane=lane,
        candidate=candidate,
        lens_point=proj.lens_point,
        near_point=near_point,
    )


def visible(scene: mi.Scene, shift: PairShift, active: mi.Bool) -> mi.Bool:
    """Is y the first hit of k's camera ray through it?  The shadow ray runs from y,
    offset off its surface towards k as Mitsuba spawns rays (Interaction::offset_p),
    to the point of k's near plane where that camera ray starts, and is not
    shortened: nothing of the scene is at its end, and the offset, scaled to y's
    coordinates, keeps it off y's own surface.  (Shortened by Mitsuba's relative
    ShadowEpsilon at y's end, it skipped an occluder within a thousandth of the
    distance of y: k saw y through the foot of a wall or object standing on y's
    surface, a bright line along the occluder's silhouette.)"""
    si = shift.si
    mag = (1 + dr.max(dr.abs(si.p))) * mi.math.RayEpsilon
    y = dr.fma(dr.mulsign(mag, dr.dot(si.n, shift.near_point - si.p)), si.n, si.p)
    d = shift.near_point - y
    dist = dr.norm(d)
    if BROKEN_SHORTENED:
        # The old ray: from the near plane to y, ShadowEpsilon short of it.
        ray = mi.Ray3f(
            shift.near_point, -d / dist, dist * (1 - mi.math.ShadowEpsilon), si.time, si.wavelengths
        )
    else:
        ray = mi.Ray3f(y, d / dist, dist, si.time, si.wavelengths)
    return ~scene.ray_test(ray, active)
