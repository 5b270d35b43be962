"""The shift of a prefix to every observer, and the cheap tests (pair lanes).

Pair lane ``e = p * K + k`` holds prefix p (native observer l, hit y, lens
sample u) seen by observer k.  The shift keeps y, the time and the canonical
lens sample u, and moves the film point to where the ray from k's lens point
through y lands on k's film (:meth:`CameraArray.project`).  Cheap tests: y in
front of k, inside k's film, on the same side of the surface as l's lens
point.  The native pair (k = l) always passes and keeps l's own film point.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi

from ..camera import CameraArray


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
    K: int,
) -> tuple[mi.UInt32, mi.UInt32, PairShift]:
    """Expand P prefixes to P * K pair lanes; returns (p, k, shift)."""
    P = dr.width(native)
    e = dr.arange(mi.UInt32, P * K)
    p = e // K
    k = e - p * K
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
    return p, k, shift


def visible(scene: mi.Scene, shift: PairShift, active: mi.Bool) -> mi.Bool:
    """Shadow ray from y to k's near plane (the camera ray of k starts there)."""
    ray = shift.si.spawn_ray_to(shift.near_point)
    return ~scene.ray_test(ray, active)
