"""The shift of a prefix to every observer, and the cheap tests (pair lanes).

The observers that take part in a chunk are its *members* (all observers for
a static scene; those whose shutter is open at the chunk's time in motion
passes), M of them.  Pair lane ``e = i * P + p`` (:mod:`mvpt.sharing.pairs`)
holds prefix p (native observer l, hit y, lens sample u) seen by member i,
observer ``k = ids[i]``.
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

from ..camera import CameraArray
from .pairs import PairLanes


@dataclass
class Members:
    """The observers sharing paths in one chunk: ``ids[i]`` for slot i < count;
    ``slot[k]`` is the slot of observer k (``count`` for non-members)."""

    ids: mi.UInt32
    slot: mi.UInt32
    count: int

    @staticmethod
    def of(member_mask: np.ndarray) -> Members:
        ids = np.flatnonzero(member_mask).astype(np.uint32)
        slot = np.full(len(member_mask), len(ids), dtype=np.uint32)
        slot[ids] = np.arange(len(ids), dtype=np.uint32)
        return Members(ids=mi.UInt32(ids), slot=mi.UInt32(slot), count=len(ids))


@dataclass
class PairShift:
    si: mi.SurfaceInteraction3f  # the prefix's hit, with wi set to k's view direction
    film: mi.Point2f  # k's film point
    g: mi.Float  # film density g_k = |d x_k / d A_y|
    native: mi.Bool  # k == l
    candidate: mi.Bool  # passed the cheap tests (always true for the native pair)
    lens_point: mi.Point3f  # k's lens point
    near_point: mi.Point3f  # where the segment y -> lens point crosses k's near plane


#: 4-float packets per prefix in the shift's packed record (:func:`prefix_record`).
PREFIX_PACKETS = 6


def prefix_record(
    si: mi.SurfaceInteraction3f,
    native: mi.UInt32,
    native_film: mi.Point2f,
    lens: mi.Point2f,
    lanes: mi.UInt32,
) -> mi.Float:
    """What the shift reads of each prefix, packed into six 4-float packets
    per prefix (prefix q = entry ``lanes[q]`` of the arrays given): y, time;
    n, film x; the shading frame's s, t, n with film y, lens u; the local wi,
    the native observer.  The pair lanes read it with 6 packet gathers instead
    of 24 gathers of one float (see :class:`mvpt.camera.CameraArray`)."""
    Q = dr.width(lanes)
    g = dr.gather(mi.SurfaceInteraction3f, si, lanes)
    film = dr.gather(mi.Point2f, native_film, lanes)
    u = dr.gather(mi.Point2f, lens, lanes)
    l = mi.Float(dr.gather(mi.UInt32, native, lanes))  # exact below 2^24
    f = g.sh_frame
    packets = (
        (g.p, g.time),
        (g.n, film.x),
        (f.s, film.y),
        (f.t, u.x),
        (f.n, u.y),
        (g.wi, l),
    )
    record = dr.zeros(mi.Float, Q * PREFIX_PACKETS * 4)
    base = dr.arange(mi.UInt32, Q) * PREFIX_PACKETS
    for i, (v, w) in enumerate(packets):
        dr.scatter(record, mi.Vector4f(v.x, v.y, v.z, w), base + i)
    return record


def shift_to_observers(
    cameras: CameraArray,
    si: mi.SurfaceInteraction3f,
    native: mi.UInt32,
    native_film: mi.Point2f,
    lens: mi.Point2f,
    members: Members,
    lanes: mi.UInt32,
) -> tuple[PairLanes, mi.UInt32, PairShift]:
    """Expand Q prefixes to Q * M pair lanes; returns (pair lanes, observer k, shift).

    Prefix q is entry ``lanes[q]`` of the arrays given (the chunk's shareable
    prefixes).  The values the shift needs come from their packed record
    (:func:`prefix_record`, evaluated here); the other fields of ``shift.si``
    (what a BSDF or an emitter reads) are gathered from ``si``.  Every native
    observer must be a member.
    """
    record = prefix_record(si, native, native_film, lens, lanes)
    dr.eval(record)
    pairs = PairLanes.make(dr.width(lanes), members.count)
    k = dr.gather(mi.UInt32, members.ids, pairs.slot)
    base = pairs.p * PREFIX_PACKETS
    y, n, s, t, n_sh, wi = (dr.gather(mi.Vector4f, record, base + i) for i in range(6))
    si_k = dr.gather(mi.SurfaceInteraction3f, si, dr.gather(mi.UInt32, lanes, pairs.p))
    si_k.p, si_k.time = mi.Point3f(y.x, y.y, y.z), y.w
    si_k.n = mi.Normal3f(n.x, n.y, n.z)
    si_k.sh_frame = mi.Frame3f(
        mi.Vector3f(s.x, s.y, s.z), mi.Vector3f(t.x, t.y, t.z), mi.Normal3f(n_sh.x, n_sh.y, n_sh.z)
    )
    wi_native = mi.Vector3f(wi.x, wi.y, wi.z)
    is_native = k == mi.UInt32(wi.w)
    proj = cameras.project(k, si_k.p, mi.Point2f(t.w, n_sh.w))
    same_side = dr.dot(si_k.n, proj.direction) * dr.dot(si_k.n, si_k.to_world(wi_native)) > 0
    candidate = is_native | (proj.valid & same_side)
    g = CameraArray.film_density(proj, si_k.n)
    si_k.wi = dr.select(is_native, wi_native, si_k.to_local(proj.direction))
    film = dr.select(is_native, mi.Point2f(n.w, s.w), proj.film)
    near = cameras.params(k).near
    near_point = proj.lens_point + (si_k.p - proj.lens_point) * (near / proj.q_z)
    shift = PairShift(
        si=si_k,
        film=film,
        g=g,
        native=is_native,
        candidate=candidate,
        lens_point=proj.lens_point,
        near_point=near_point,
    )
    return pairs, k, shift


def visible(scene: mi.Scene, shift: PairShift, active: mi.Bool) -> mi.Bool:
    """Shadow ray from y to k's near plane (the camera ray of k starts there)."""
    ray = shift.si.spawn_ray_to(shift.near_point)
    return ~scene.ray_test(ray, active)
