"""Observers (camera + film + shutter) and rigs that build lists of them.

An observer is one integral to estimate: a pinhole (``aperture_radius == 0``)
or thin-lens camera, its film and its exposure interval ``[t0, t1]`` with a
box shutter.  Observers are plain host-side data; :mod:`mvpt.camera` packs a
list of them into Dr.Jit arrays for the kernels.

Conventions follow Mitsuba's ``perspective`` / ``thinlens`` sensors: the camera
looks from ``origin`` to ``target`` with ``up`` roughly up, ``fov`` is the
horizontal field of view in degrees, pixel (0, 0) is the top-left corner.

Rigs build observer lists around one base observer (the scene's camera):

=========================  ====================================================
``single``                 the base camera
``stereo:IOD[:CONV]``      two cameras IOD apart along the camera's right
                           axis; parallel axes, or toed in to meet at CONV
``grid:NxM:SPACING``       an N (columns) x M (rows) light-field array in the
                           camera's image plane, parallel optical axes (a
                           thin-lens base keeps its focus distance, so all
                           share one focus plane)
``orbit:N:DEGREES``        N cameras on an arc of DEGREES around the target,
                           about the up axis, centred on the base camera
``frames:F[:FPS[:SHUT]]``  F frames of the base camera (or of a keyframed
                           camera path), frame i exposed over
                           [i/FPS, (i + SHUT)/FPS]; SHUT > 1 overlaps frames
=========================  ====================================================
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace

import numpy as np

from .errors import MvptError

Vec3 = tuple[float, float, float]

PIXEL_FILTERS = ("box", "tent")


@dataclass(frozen=True)
class Observer:
    """One camera with its film and shutter."""

    name: str
    origin: Vec3
    target: Vec3
    up: Vec3 = (0.0, 1.0, 0.0)
    fov: float = 39.3077
    width: int = 256
    height: int = 256
    aperture_radius: float = 0.0
    focus_distance: float = 1.0
    t0: float = 0.0
    t1: float = 1.0
    pixel_filter: str = "box"
    near_clip: float = 1e-2
    #: Film position (pixels, x right, y down from the top-left corner) of the
    #: optical axis; None: the film centre (W/2, H/2).  Off-centre is an
    #: off-axis (shifted) projection, as light-field displays and calibrated
    #: cameras (NeRF's cx, cy; COLMAP's PINHOLE) use.
    principal_point: tuple[float, float] | None = None

    @property
    def is_thin_lens(self) -> bool:
        return self.aperture_radius > 0.0

    @property
    def pixel_count(self) -> int:
        return self.width * self.height

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(right, up, forward) unit vectors in world space (Mitsuba's look_at)."""
        o, t, u = (np.asarray(v, dtype=np.float64) for v in (self.origin, self.target, self.up))
        forward = t - o
        forward /= np.linalg.norm(forward)
        left = np.cross(u, forward)
        left /= np.linalg.norm(left)
        up = np.cross(forward, left)
        return -left, up, forward

    def validate(self, key: str = "observer") -> Observer:
        """Raise MvptError naming the bad field; return self when all is well."""

        def bad(field: str, msg: str) -> MvptError:
            return MvptError(msg, key=f"{key}.{field}" if key else field)

        if not self.name or not re.fullmatch(r"[A-Za-z0-9_.-]+", self.name):
            raise bad(
                "name", f"{self.name!r} is not a usable observer name (letters, digits, _ . -)"
            )
        for field in ("origin", "target", "up"):
            v = getattr(self, field)
            if len(v) != 3 or not all(math.isfinite(float(c)) for c in v):
                raise bad(field, f"needs three finite numbers, got {v!r}")
        if not (0.0 < self.fov < 180.0):
            raise bad("fov", f"must lie in (0, 180) degrees, got {self.fov}")
        if self.width < 1 or self.height < 1:
            raise bad("resolution", f"film is empty ({self.width}x{self.height}); use e.g. 256x256")
        if self.aperture_radius < 0.0:
            raise bad("aperture_radius", f"must be >= 0, got {self.aperture_radius}")
        if self.is_thin_lens and not self.focus_distance > 0.0:
            raise bad("focus_distance", f"must be > 0 for a thin lens, got {self.focus_distance}")
        if not self.t1 >= self.t0:
            raise bad("shutter", f"closes ({self.t1}) before it opens ({self.t0})")
        if self.pixel_filter not in PIXEL_FILTERS:
            raise bad(
                "pixel_filter", f"unknown filter {self.pixel_filter!r}; use one of {PIXEL_FILTERS}"
            )
        o, t = np.asarray(self.origin), np.asarray(self.target)
        if np.linalg.norm(t - o) == 0.0:
            raise bad("target", "coincides with the origin; the camera has no viewing direction")
        fwd = (t - o) / np.linalg.norm(t - o)
        if np.linalg.norm(np.cross(np.asarray(self.up, dtype=float), fwd)) < 1e-9:
            raise bad("up", "is parallel to the viewing direction; pick another up vector")
        return self

    def moved(self, offset: np.ndarray, name: str) -> Observer:
        """The same camera translated by ``offset`` (target moves too: parallel axes)."""
        o = np.asarray(self.origin) + offset
        t = np.asarray(self.target) + offset
        return replace(self, name=name, origin=_vec(o), target=_vec(t))

    def resized(self, width: int, height: int) -> Observer:
        """The same camera on a film of another size: the horizontal fov kept, the
        principal point at the same place relative to the film."""
        pp = self.principal_point
        if pp is not None:
            pp = (pp[0] * width / self.width, pp[1] * height / self.height)
        return replace(self, width=width, height=height, principal_point=pp)


def _vec(a) -> Vec3:
    return (float(a[0]), float(a[1]), float(a[2]))


# ---------------------------------------------------------------------------
# Rigs
# ---------------------------------------------------------------------------


def _check_single() -> None:
    pass


def _check_stereo(iod: float, convergence: float | None = None) -> None:
    if not iod > 0:
        raise MvptError(f"interocular distance must be > 0, got {iod}", key="rig")
    if convergence is not None and not convergence > 0:
        raise MvptError(f"convergence distance must be > 0, got {convergence}", key="rig")


def _check_grid(columns: int, rows: int, spacing: float) -> None:
    if columns < 1 or rows < 1:
        raise MvptError(f"grid needs at least 1x1 cameras, got {columns}x{rows}", key="rig")
    if columns * rows > 1 and not spacing > 0:
        raise MvptError(f"grid spacing must be > 0, got {spacing}", key="rig")


def _check_orbit(count: int, degrees: float) -> None:
    if count < 1:
        raise MvptError(f"orbit needs at least 1 camera, got {count}", key="rig")
    if not (0 <= degrees <= 360):
        raise MvptError(f"orbit arc must lie in [0, 360] degrees, got {degrees}", key="rig")


def _check_frames(frames: int, fps: float = 24.0, shutter: float = 0.5) -> None:
    if frames < 1:
        raise MvptError(f"frames needs at least 1 frame, got {frames}", key="rig")
    if not fps > 0:
        raise MvptError(f"fps must be > 0, got {fps}", key="rig")
    if not shutter > 0:
        raise MvptError(f"shutter fraction must be > 0, got {shutter}", key="rig")


def rig_single(base: Observer) -> list[Observer]:
    return [base]


def rig_stereo(base: Observer, iod: float, convergence: float | None = None) -> list[Observer]:
    """Left and right eye ``iod`` apart; parallel unless a convergence distance is given."""
    _check_stereo(iod, convergence)
    right, _, forward = base.basis()
    out = []
    for name, sign in (("left", -1.0), ("right", 1.0)):
        cam = base.moved(sign * 0.5 * iod * right, f"{base.name}-{name}" if base.name else name)
        if convergence is not None:
            focus = np.asarray(base.origin) + convergence * forward
            cam = replace(cam, target=_vec(focus))
        out.append(cam)
    return out


def rig_grid(base: Observer, columns: int, rows: int, spacing: float) -> list[Observer]:
    """An N x M camera array in the base camera's image plane, row-major from the top left."""
    _check_grid(columns, rows, spacing)
    right, up, _ = base.basis()
    out = []
    for r in range(rows):
        for c in range(columns):
            dx = (c - 0.5 * (columns - 1)) * spacing
            dy = (0.5 * (rows - 1) - r) * spacing
            out.append(base.moved(dx * right + dy * up, f"{base.name}-r{r}c{c}"))
    return out


def rig_orbit(base: Observer, count: int, degrees: float) -> list[Observer]:
    """``count`` cameras on an arc of ``degrees`` around the target, centred on the base."""
    _check_orbit(count, degrees)
    axis = np.asarray(base.up, dtype=float)
    axis /= np.linalg.norm(axis)
    t = np.asarray(base.target, dtype=float)
    rel = np.asarray(base.origin, dtype=float) - t
    out = []
    # A full circle spaces the cameras degrees / count apart (no duplicate at
    # both ends); a partial arc puts cameras at both of its ends.
    full_circle = degrees >= 360.0
    step = degrees / count if full_circle else degrees / max(count - 1, 1)
    start = 0.0 if full_circle else -0.5 * degrees
    for i in range(count):
        a = 0.0 if count == 1 else math.radians(start + step * i)
        # Rodrigues' rotation of the camera offset about the up axis through the target.
        rot = (
            rel * math.cos(a)
            + np.cross(axis, rel) * math.sin(a)
            + axis * np.dot(axis, rel) * (1 - math.cos(a))
        )
        out.append(replace(base, name=f"{base.name}-orbit{i:02d}", origin=_vec(t + rot)))
    return out


def rig_frames(
    base: Observer, frames: int, fps: float = 24.0, shutter: float = 0.5, camera_path=None
) -> list[Observer]:
    """``frames`` observers of one camera, frame i open over [i/fps, (i + shutter)/fps].

    ``camera_path`` (optional) maps a time to an Observer pose (used by animated
    jobs); the pose at the frame's mid-exposure is taken.
    """
    _check_frames(frames, fps, shutter)
    out = []
    for i in range(frames):
        t0, t1 = i / fps, (i + shutter) / fps
        cam = base if camera_path is None else camera_path(0.5 * (t0 + t1))
        out.append(replace(cam, name=f"{base.name}-frame{i:04d}", t0=t0, t1=t1))
    return out


RIG_SYNTAX = {
    "single": "single",
    "stereo": "stereo:IOD[:CONVERGENCE]",
    "grid": "grid:NxM:SPACING",
    "orbit": "orbit:N:DEGREES",
    "frames": "frames:F[:FPS[:SHUTTER]]",
}


@dataclass(frozen=True)
class Rig:
    """A rig spec parsed and checked; :meth:`build` puts it around a base camera."""

    spec: str
    kind: str
    args: tuple

    @staticmethod
    def parse(spec: str) -> Rig:
        """Parse a spec such as ``grid:3x3:0.05``; MvptError (key ``rig``) if it is wrong."""
        kind, _, rest = spec.strip().partition(":")
        fields = rest.split(":") if rest else []

        def fail(msg: str) -> MvptError:
            syntax = RIG_SYNTAX.get(kind)
            hint = (
                f"expected {syntax}" if syntax else "use one of: " + ", ".join(RIG_SYNTAX.values())
            )
            return MvptError(f"{msg} in {spec.strip()!r}; {hint}", key="rig")

        def num(s: str, cast=float):
            try:
                value = cast(s)
            except ValueError:
                what = "a whole number" if cast is int else "a number"
                raise fail(f"{s!r} is not {what}") from None
            if not math.isfinite(value):
                raise fail(f"{s!r} is not a finite number")
            return value

        args: tuple | None = None
        if kind == "single" and not fields:
            args = ()
        elif kind == "stereo" and 1 <= len(fields) <= 2:
            args = (num(fields[0]), num(fields[1]) if len(fields) > 1 else None)
        elif kind == "grid" and len(fields) == 2:
            m = re.fullmatch(r"(\d+)x(\d+)", fields[0])
            if not m:
                raise fail(f"{fields[0]!r} is not NxM")
            args = (int(m.group(1)), int(m.group(2)), num(fields[1]))
        elif kind == "orbit" and len(fields) == 2:
            args = (num(fields[0], int), num(fields[1]))
        elif kind == "frames" and 1 <= len(fields) <= 3:
            fps = num(fields[1]) if len(fields) > 1 else 24.0
            shutter = num(fields[2]) if len(fields) > 2 else 0.5
            args = (num(fields[0], int), fps, shutter)
        elif kind in RIG_SYNTAX:
            raise fail("wrong number of fields")
        else:
            raise fail(f"unknown rig {kind!r}")
        _RIGS[kind][0](*args)
        return Rig(spec, kind, args)

    def build(self, base: Observer, camera_path=None) -> list[Observer]:
        """The observers around ``base``; ``camera_path`` (a function of time
        returning an Observer pose) moves the camera of a ``frames`` rig."""
        make = _RIGS[self.kind][1]
        if self.kind == "frames":
            return make(base, *self.args, camera_path=camera_path)
        return make(base, *self.args)


#: Each rig's check of its arguments and its builder.
_RIGS = {
    "single": (_check_single, rig_single),
    "stereo": (_check_stereo, rig_stereo),
    "grid": (_check_grid, rig_grid),
    "orbit": (_check_orbit, rig_orbit),
    "frames": (_check_frames, rig_frames),
}


def parse_rig(spec: str, base: Observer, camera_path=None) -> list[Observer]:
    """Build the observers of a rig spec such as ``grid:3x3:0.05`` around ``base``."""
    return Rig.parse(spec).build(base, camera_path)


def open_together(observers: list[Observer]) -> bool:
    """Whether two observers are open at a time: their shutters [t0, t1] overlap
    (intervals that only touch do not; an instant inside another's interval does)."""
    order = sorted(observers, key=lambda o: (o.t0, o.t1))
    for i, a in enumerate(order):
        for b in order[i + 1 :]:
            if b.t0 > a.t1:
                break
            if b.t0 < a.t1 or a.t0 == a.t1 or b.t0 == b.t1:
                return True
    return False


def validate_observers(observers: list[Observer]) -> list[Observer]:
    if not observers:
        raise MvptError("no observers: give a rig or a scene with at least one sensor", key="rig")
    names = set()
    for i, obs in enumerate(observers):
        obs.validate(key=f"observers[{i}]")
        if obs.name in names:
            raise MvptError(f"observer name {obs.name!r} is used twice", key=f"observers[{i}].name")
        names.add(obs.name)
    return observers
