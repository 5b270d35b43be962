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


def shift_to_observers(
    cameras: CameraArray,
    si: mi.SurfaceInteraction3f,
    native: mi.UInt32,
    native_film: mi.Point2f,
    lens: mi.Point2f,
    shareable: mi.Bool,
    members: Members,
    lanes: mi.UInt32 | None = None,
) -> tuple[PairLanes, mi.UInt32, PairShift]:
    """Expand P prefixes to P * M pair lanes; returns (pair lanes, observer k, shift).

    ``lanes``: prefix p is entry ``lanes[p]`` of the arrays given (the
    shareable ones of a chunk, gathered straight from the chunk's arrays:
    from a gathered copy, each of its fields took a kernel of its own);
    None: entry p.  Every native observer must be a member.
    """
    pairs = PairLanes.make(dr.width(native if lanes is None else lanes), members.count)
    p = pairs.p if lanes is None else dr.gather(mi.UInt32, lanes, pairs.p)
    k = dr.gather(mi.UInt32, members.ids, pairs.slot)
    si_k = dr.gather(mi.SurfaceInteraction3f, si, p)
    l = dr.gather(mi.UInt32, native, p)
    u = dr.gather(mi.Point2f, lens, p)
    is_native = k == l
    proj = cameras.project(k, si_k.p, u)
    wi_native = si_k.to_world(si_k.wi)
    n = si_k.n
    same_side = dr.dot(n, proj.direction) * dr.dot(n, wi_native) > 0
    shareable_p = dr.gather(mi.Bool, shareable, p)
    candidate = is_native | (shareable_p & proj.valid & same_side)
    g = CameraArray.film_density(proj, n)
    si_k.wi = dr.select(is_native, si_k.wi, si_k.to_local(proj.direction))
    film = dr.select(is_native, dr.gather(mi.Point2f, native_film, p), proj.film)
    near = dr.gather(mi.Float, cameras.near, k)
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
