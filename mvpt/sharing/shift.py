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
from ..camera import CameraArray
from .pairs import PairLanes


@dataclass(frozen=True)
class Members:
    """The observers sharing paths in one chunk: ``ids[i]`` for slot i < count;
    ``slot[k]`` is the slot of observer k (``count`` for non-members)."""

    ids: tuple[int, ...]
    slot: mi.UInt32

    @property
    def count(self) -> int:
        return len(self.ids)

    @staticmethod
    def of(member_mask: np.ndarray) -> Members:
        ids = np.flatnonzero(member_mask).astype(np.uint32)
        slot = np.full(len(member_mask), len(ids), dtype=np.uint32)
        slot[ids] = np.arange(len(ids), dtype=np.uint32)
        return Members(ids=tuple(map(int, ids)), slot=jit_array(mi.UInt32, slot))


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


def shift_pairs(
    cameras: CameraArray,
    si: mi.SurfaceInteraction3f,
    native: mi.UInt32,
    native_film: mi.Point2f,
    lens: mi.Point2f,
    pairs: PairLanes,
    lanes: mi.UInt32,
) -> PairShift:
    """The shift of every pair lane's prefix to its observer.

    Prefix q is entry ``lanes[q]`` of the arrays given (the chunk's shareable
    prefixes), gathered straight from the chunk's arrays (a gathered copy
    would take a kernel per field).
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
    )


def shift_to(
    cameras: CameraArray,
    si: mi.SurfaceInteraction3f,
    native: mi.UInt32,
    native_film: mi.Point2f,
    lens: mi.Point2f,
    k: mi.UInt32,
    lane: mi.UInt32 | None,
) -> PairShift:
    """The shift of each lane's prefix (hit ``si``, native observer and film
    point, lens sample) to observer ``k``, and its cheap tests: per pair lane
    (:func:`shift_pairs`) or per prefix lane, one member at a time
    (:mod:`mvpt.integrators.fused`).  ``si`` is copied, not changed."""
    si_k = mi.SurfaceInteraction3f(si)
    wi_native = mi.Vector3f(si_k.wi)
    is_native = k == native
    proj = cameras.project(k, si_k.p, lens)
    same_side = dr.dot(si_k.n, proj.direction) * dr.dot(si_k.n, si_k.to_world(wi_native)) > 0
    candidate = is_native | (proj.valid & same_side)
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
    """Is y the first hit of k's camera ray through it?  The shadow ray runs from
    k's near plane (where that camera ray starts, with no epsilon) to y offset off
    its surface, shortened there by Mitsuba's relative ShadowEpsilon.  (From y to
    the near plane instead, that shortening would skip a wall a few thousandths
    of the distance in front of the camera.)"""
    si = shift.si
    # Interaction::offset_p (not bound in Python): y moved off its surface towards k.
    mag = (1 + dr.max(dr.abs(si.p))) * mi.math.RayEpsilon
    y = dr.fma(dr.mulsign(mag, dr.dot(si.n, shift.near_point - si.p)), si.n, si.p)
    d = y - shift.near_point
    dist = dr.norm(d)
    ray = mi.Ray3f(
        mi.Point3f(shift.near_point),
        d / dist,
        dist * (1 - mi.math.ShadowEpsilon),
        si.time,
        si.wavelengths,
    )
    return ~scene.ray_test(ray, active)
