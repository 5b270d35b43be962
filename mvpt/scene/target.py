"""The point a rig turns about: given, or the scene point the base camera looks at.

Rigs that turn about a point or frame the plane through it (orbit, sphere,
hemisphere, quilt, off-axis grid: :attr:`mvpt.observers.Rig.uses_target`) need
the point the base camera looks at.  A built-in scene's camera has one (its
``target``); a camera from a scene file has only a direction (its Observer's
``target`` is one unit ahead, :func:`mvpt.scene.loader.observer_from_sensor`),
so the point is found in the scene, along the ray through the film centre:

1. a thin lens: its focus point (focus distance along the axis);
2. else the first surface the ray hits (past the near clip);
3. else the centre of the scene's bounding box.

``--target X,Y,Z`` (job key ``target``) overrides all of them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..observers import Observer, Vec3

if TYPE_CHECKING:  # pragma: no cover
    import mitsuba as mi

#: How the target was chosen (stats.json's ``target.from``).
GIVEN, CAMERA, FOCUS, CENTRE_RAY, SCENE_CENTRE = (
    "given",
    "camera target",
    "focus distance",
    "centre ray",
    "scene centre",
)


@dataclass(frozen=True)
class Target:
    """The point a rig turns about and how it was chosen."""

    point: Vec3
    how: str

    def as_dict(self) -> dict:
        return {"point": list(self.point), "from": self.how}


def centre_ray(camera: Observer) -> tuple[np.ndarray, np.ndarray]:
    """(origin, unit direction) of the ray through the film centre and the lens centre
    (the optical axis, or for an off-axis camera the ray through (s_x, s_y, 1))."""
    right, up, forward = camera.basis()
    sx, sy = camera.axis_shift()
    d = forward - sx * right + sy * up  # camera frame x is left = -right
    return np.asarray(camera.origin, dtype=float), d / np.linalg.norm(d)


def look_at_point(
    scene: mi.Scene, camera: Observer, given: Vec3 | None = None, aimed: bool = False
) -> Target:
    """The target of a rig around ``camera``: ``given``, else the camera's own target
    where it is ``aimed`` at one (built-in scenes), else the scene point it looks at."""
    if given is not None:
        return Target(tuple(float(c) for c in given), GIVEN)
    if aimed:
        return Target(camera.target, CAMERA)
    origin, d = centre_ray(camera)
    if camera.is_thin_lens:
        # The focus plane is z = F in the camera frame; the centre ray meets it at F / d_z.
        t = camera.focus_distance / float(d @ camera.basis()[2])
        return Target(_vec(origin + t * d), FOCUS)
    import drjit as dr
    import mitsuba as mi

    near = camera.near_clip / float(d @ camera.basis()[2])
    ray = mi.Ray3f(mi.Point3f(*_vec(origin + near * d)), mi.Vector3f(*_vec(d)), time=camera.t0)
    si = scene.ray_intersect(ray)
    if bool(dr.ravel(si.is_valid())[0]):
        p = [float(dr.ravel(c)[0]) for c in (si.p.x, si.p.y, si.p.z)]
        return Target(_vec(p), CENTRE_RAY)
    box = scene.bbox()
    if box.valid():
        return Target(_vec(np.asarray(box.center(), dtype=float)), SCENE_CENTRE)
    return Target(camera.target, CAMERA)


def _vec(a) -> Vec3:
    return (float(a[0]), float(a[1]), float(a[2]))
