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
``grid:NxM:SPACING:offaxis``
                           the same array, each view's principal point
                           shifted so that all frame the base view's rectangle
                           on the focal plane (below)
``orbit:N:DEGREES``        N cameras on an arc of DEGREES around the target,
                           about the up axis, centred on the base camera
``sphere:N[:RADIUS]``      N cameras on a sphere about the target (Fibonacci
                           points), each looking at it; RADIUS: the base
                           camera's distance to the target
``hemisphere:N[:RADIUS]``  the same on the half above the target (along up)
``quilt:N[:CONE]``         N views on a line along the camera's right axis,
                           spread over a view cone of CONE degrees (35) seen
                           from the target, left to right, parallel axes and
                           off-axis films framing the focal plane's rectangle
                           (a light-field display's quilt)
``frames:F[:FPS[:SHUT]]``  F frames of the base camera (or of a keyframed
                           camera path), frame i exposed over
                           [t_0 + i/FPS, t_0 + (i + SHUT)/FPS]; SHUT > 1
                           overlaps frames; t_0 = 0 and FPS 24 by default,
                           for an imported animation (glTF) t_0 its start and
                           FPS (F - 1) / its duration: the frames span it
                           (``frames:F::SHUT`` keeps that FPS)
=========================  ====================================================

The *target* of the rigs that turn about a point or frame a plane (orbit,
sphere, hemisphere, quilt, off-axis grid) is given to :meth:`Rig.build`
(:func:`mvpt.scene.target.look_at_point` finds it in the scene: the thin
lens's focus point, the first hit of the centre ray, the scene's centre);
without one it is the base camera's own ``target``.  The *focal plane* is the plane
through the target perpendicular to the base camera's axis: an off-axis view
at offset (dx, dy) in the image plane (right, up) from the base, the plane at
depth D, keeps the rectangle the base frames there with the axis shift
(s_x, s_y) = base's + (dx / D, -dy / D) (camera frame: x left, y up).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace

import numpy as np

from .errors import MvptError

Vec3 = tuple[float, float, float]

#: Pixel filters (:mod:`mvpt.filters`): box (the pixel's square), tent
#: (radius 1 pixel) and Mitsuba 3's windowed gaussian (radius 4 stddev).
PIXEL_FILTERS = ("box", "tent", "gaussian")
#: Mitsuba's default stddev of the gaussian (pixels); the largest mvpt takes
#: (a splat visits ceil(8 stddev)^2 pixels).
GAUSSIAN_STDDEV = 0.5
MAX_GAUSSIAN_STDDEV = 1.0


def filter_radius(name: str, stddev: float = GAUSSIAN_STDDEV) -> float:
    """Half the width of a pixel filter's support, in pixels."""
    return {"box": 0.5, "tent": 1.0}.get(name, 4.0 * stddev)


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
    #: The gaussian pixel filter's standard deviation (pixels).
    filter_stddev: float = GAUSSIAN_STDDEV
    #: Whether border pixels take their whole filter, with film points beyond
    #: the film's edge (Mitsuba's ``sample_border = true``); False: the filter
    #: is cut at the edge and renormalised (Mitsuba's default).  Box: no matter.
    sample_border: bool = True

    @property
    def is_thin_lens(self) -> bool:
        return self.aperture_radius > 0.0

    @property
    def filter_radius(self) -> float:
        """Half the width of the pixel filter's support (pixels)."""
        return filter_radius(self.pixel_filter, self.filter_stddev)

    @property
    def film_margin(self) -> float:
        """How far beyond the film's edge its native film points reach (pixels)."""
        return 0.0 if self.pixel_filter == "box" else self.filter_radius - 0.5

    @property
    def pixel_count(self) -> int:
        return self.width * self.height

    @property
    def tan_half_fov(self) -> float:
        """tan(fov_x / 2): half the film's width on the plane z = 1 of the camera frame."""
        return math.tan(math.radians(self.fov) / 2)

    def axis_shift(self) -> tuple[float, float]:
        """Where the film centre's ray crosses the plane z = 1 of the camera frame
        (x left, y up): (0, 0) for a centred principal point (p_x, p_y), else
        ``s_x = (2 p_x / W - 1) tan(fov_x / 2)``, ``s_y = (2 p_y / H - 1) tan(fov_y / 2)``."""
        if self.principal_point is None:
            return (0.0, 0.0)
        tan_x = self.tan_half_fov
        tan_y = tan_x * self.height / self.width
        px, py = self.principal_point
        return ((2.0 * px / self.width - 1.0) * tan_x, (2.0 * py / self.height - 1.0) * tan_y)

    def with_axis_shift(self, shift_x: float, shift_y: float, name: str | None = None) -> Observer:
        """The same camera with the principal point that gives :meth:`axis_shift` = (s_x, s_y)."""
        tan_x = self.tan_half_fov
        tan_y = tan_x * self.height / self.width
        px = 0.5 * self.width * (1.0 + shift_x / tan_x)
        py = 0.5 * self.height * (1.0 + shift_y / tan_y)
        centred = shift_x == 0.0 and shift_y == 0.0
        return replace(self, name=name or self.name, principal_point=None if centred else (px, py))

    def resized(self, width: int, height: int) -> Observer:
        """The same camera with a film of width x height; a principal point keeps its
        place relative to the film (scaled by the ratios of the sizes)."""
        pp = self.principal_point
        if pp is not None:
            pp = (pp[0] * width / self.width, pp[1] * height / self.height)
        return replace(self, width=width, height=height, principal_point=pp)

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
        if not (0.0 < self.filter_stddev <= MAX_GAUSSIAN_STDDEV):
            raise bad(
                "filter_stddev",
                f"must lie in (0, {MAX_GAUSSIAN_STDDEV}] pixels, got {self.filter_stddev}",
            )
        pp = self.principal_point
        if pp is not None and (len(pp) != 2 or not all(math.isfinite(float(c)) for c in pp)):
            raise bad("principal_point", f"needs two finite numbers (pixels), got {pp!r}")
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


def _check_grid(columns: int, rows: int, spacing: float, offaxis: bool = False) -> None:
    if columns < 1 or rows < 1:
        raise MvptError(f"grid needs at least 1x1 cameras, got {columns}x{rows}", key="rig")
    if columns * rows > 1 and not spacing > 0:
        raise MvptError(f"grid spacing must be > 0, got {spacing}", key="rig")


def _check_orbit(count: int, degrees: float) -> None:
    if count < 1:
        raise MvptError(f"orbit needs at least 1 camera, got {count}", key="rig")
    if not (0 <= degrees <= 360):
        raise MvptError(f"orbit arc must lie in [0, 360] degrees, got {degrees}", key="rig")


def _check_sphere(count: int, radius: float | None = None, rig: str = "sphere") -> None:
    if count < 1:
        raise MvptError(f"{rig} needs at least 1 camera, got {count}", key="rig")
    if radius is not None and not radius > 0:
        raise MvptError(f"{rig} radius must be > 0, got {radius}", key="rig")


def _check_hemisphere(count: int, radius: float | None = None) -> None:
    _check_sphere(count, radius, "hemisphere")


def _check_quilt(count: int, cone: float = 35.0) -> None:
    if count < 1:
        raise MvptError(f"quilt needs at least 1 view, got {count}", key="rig")
    if not (0 < cone < 180):
        raise MvptError(f"quilt view cone must lie in (0, 180) degrees, got {cone}", key="rig")


#: Frames per second of a frames rig without one and without an animation's time range.
DEFAULT_FPS = 24.0


def _check_frames(frames: int, fps: float | None = None, shutter: float = 0.5) -> None:
    if frames < 1:
        raise MvptError(f"frames needs at least 1 frame, got {frames}", key="rig")
    if fps is not None and not fps > 0:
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


def _target(base: Observer, target: Vec3 | None) -> np.ndarray:
    return np.asarray(base.target if target is None else target, dtype=float)


def focal_distance(base: Observer, target: Vec3 | None = None) -> float:
    """Depth D of the target along the base camera's axis: where its focal plane lies."""
    forward = base.basis()[2]
    depth = float((_target(base, target) - np.asarray(base.origin, dtype=float)) @ forward)
    if not depth > 0:
        raise MvptError(
            f"the target {tuple(_target(base, target))} is not in front of the camera "
            "(an off-axis rig frames the plane through it); give --target X,Y,Z in front",
            key="target",
        )
    return depth


def _offaxis(base: Observer, dx: float, dy: float, depth: float, name: str) -> Observer:
    """``base`` moved by (dx, dy) along its (right, up) axes, parallel axis, with the
    principal point that frames the base's rectangle on the plane at ``depth``."""
    right, up, _ = base.basis()
    sx, sy = base.axis_shift()
    return base.moved(dx * right + dy * up, name).with_axis_shift(sx + dx / depth, sy - dy / depth)


def rig_grid(
    base: Observer,
    columns: int,
    rows: int,
    spacing: float,
    offaxis: bool = False,
    target: Vec3 | None = None,
) -> list[Observer]:
    """An N x M camera array in the base camera's image plane, row-major from the top left;
    ``offaxis``: every view frames the base's rectangle on the focal plane through ``target``."""
    _check_grid(columns, rows, spacing, offaxis)
    right, up, _ = base.basis()
    depth = focal_distance(base, target) if offaxis else None
    out = []
    for r in range(rows):
        for c in range(columns):
            dx = (c - 0.5 * (columns - 1)) * spacing
            dy = (0.5 * (rows - 1) - r) * spacing
            name = f"{base.name}-r{r}c{c}"
            if offaxis:
                out.append(_offaxis(base, dx, dy, depth, name))
            else:
                out.append(base.moved(dx * right + dy * up, name))
    return out


def rig_quilt(
    base: Observer, count: int, cone: float = 35.0, target: Vec3 | None = None
) -> list[Observer]:
    """``count`` views on the line through the base camera along its right axis, left to
    right, at angles spread evenly over ``cone`` degrees as seen from the focal plane's
    centre (view i at x_i = D tan((i / (N - 1) - 1/2) cone), as Looking Glass places
    them); parallel axes, off-axis films that all frame the base's focal-plane rectangle."""
    _check_quilt(count, cone)
    depth = focal_distance(base, target)
    out = []
    for i in range(count):
        angle = 0.0 if count == 1 else math.radians((i / (count - 1) - 0.5) * cone)
        out.append(_offaxis(base, depth * math.tan(angle), 0.0, depth, _name(base, "quilt", i)))
    return out


def _name(base: Observer, rig: str, i: int) -> str:
    return f"{base.name}-{rig}{i:03d}"


#: Cameras closer than this angle (degrees) to the up axis take the fallback up vector.
POLE_DEGREES = 8.0


def _fibonacci(
    base: Observer, count: int, radius: float | None, target: Vec3 | None, hemisphere: bool
) -> list[Observer]:
    """Cameras at Fibonacci points of the sphere (or of its upper half) about the target.

    Point i at height z_i = 1 - (2i + 1) / N (upper half: 1 - (i + 1/2) / N) along the
    base's up axis, azimuth i times the golden angle pi (3 - sqrt 5) from the direction
    of the base camera: equal areas per point.  Each camera looks at the target with
    the base's up; within POLE_DEGREES of the axis, with the horizontal direction from
    the base camera to the target as up (so that up is never along the view).
    """
    rig = "hemisphere" if hemisphere else "sphere"
    _check_sphere(count, radius, rig)
    t = _target(base, target)
    rel = np.asarray(base.origin, dtype=float) - t
    if radius is None:
        radius = float(np.linalg.norm(rel))
        if not radius > 0:
            raise MvptError(
                "the camera sits on the target, so there is no default radius; give "
                f"{rig}:N:RADIUS",
                key="rig",
            )
    axis = np.asarray(base.up, dtype=float)
    axis /= np.linalg.norm(axis)
    x = rel - (rel @ axis) * axis
    if np.linalg.norm(x) < 1e-9 * max(np.linalg.norm(rel), 1e-30):
        x = base.basis()[0]  # the base camera on the up axis: its right axis is horizontal
    x /= np.linalg.norm(x)
    y = np.cross(axis, x)
    golden = math.pi * (3.0 - math.sqrt(5.0))
    pole = math.cos(math.radians(POLE_DEGREES))
    out = []
    for i in range(count):
        z = 1.0 - (i + 0.5) / count if hemisphere else 1.0 - (2 * i + 1) / count
        r, phi = math.sqrt(max(1.0 - z * z, 0.0)), golden * i
        d = r * math.cos(phi) * x + r * math.sin(phi) * y + z * axis
        up = axis if abs(z) < pole else -x
        cam = replace(
            base,
            name=_name(base, rig, i),
            origin=_vec(t + radius * d),
            target=_vec(t),
            up=_vec(up),
            principal_point=None,
            focus_distance=radius if base.is_thin_lens else base.focus_distance,
        )
        out.append(cam)
    return out


def rig_sphere(
    base: Observer, count: int, radius: float | None = None, target: Vec3 | None = None
) -> list[Observer]:
    """``count`` cameras on a sphere of ``radius`` about the target (thin lens: focused there)."""
    return _fibonacci(base, count, radius, target, hemisphere=False)


def rig_hemisphere(
    base: Observer, count: int, radius: float | None = None, target: Vec3 | None = None
) -> list[Observer]:
    """:func:`rig_sphere` on the half above the target along the base camera's up."""
    return _fibonacci(base, count, radius, target, hemisphere=True)


def rig_orbit(
    base: Observer, count: int, degrees: float, target: Vec3 | None = None
) -> list[Observer]:
    """``count`` cameras on an arc of ``degrees`` around the target (default: the
    base's own), centred on the base, each looking at the target."""
    _check_orbit(count, degrees)
    axis = np.asarray(base.up, dtype=float)
    axis /= np.linalg.norm(axis)
    if target is not None:
        base = replace(base, target=_vec(target))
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
    base: Observer,
    frames: int,
    fps: float | None = None,
    shutter: float = 0.5,
    camera_path=None,
    time_range: tuple[float, float] | None = None,
) -> list[Observer]:
    """``frames`` observers of one camera, frame i open over
    [start + i/fps, start + (i + shutter)/fps].

    ``camera_path`` (optional) maps a time to an Observer pose (used by animated
    jobs); the pose at the frame's mid-exposure is taken.  ``time_range`` (an
    imported animation's (start, end)): the frames start at its start, and
    without ``fps`` span it, fps = (frames - 1) / (end - start); else they start
    at 0, at DEFAULT_FPS.
    """
    _check_frames(frames, fps, shutter)
    start = time_range[0] if time_range else 0.0
    if fps is None:
        span = time_range[1] - time_range[0] if time_range else 0.0
        fps = (frames - 1) / span if frames > 1 and span > 0 else DEFAULT_FPS
    out = []
    for i in range(frames):
        t0, t1 = start + i / fps, start + (i + shutter) / fps
        cam = base if camera_path is None else camera_path(0.5 * (t0 + t1))
        out.append(replace(cam, name=f"{base.name}-frame{i:04d}", t0=t0, t1=t1))
    return out


RIG_SYNTAX = {
    "single": "single",
    "stereo": "stereo:IOD[:CONVERGENCE]",
    "grid": "grid:NxM:SPACING[:offaxis]",
    "orbit": "orbit:N:DEGREES",
    "sphere": "sphere:N[:RADIUS]",
    "hemisphere": "hemisphere:N[:RADIUS]",
    "quilt": "quilt:N[:VIEW_CONE_DEGREES]",
    "frames": "frames:F[:FPS[:SHUTTER]]",
}

#: Rigs that turn about the target or frame the focal plane through it.
TARGET_RIGS = ("orbit", "sphere", "hemisphere", "quilt")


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
        elif kind == "grid" and 2 <= len(fields) <= 3:
            m = re.fullmatch(r"(\d+)x(\d+)", fields[0])
            if not m:
                raise fail(f"{fields[0]!r} is not NxM")
            args = (int(m.group(1)), int(m.group(2)), num(fields[1]))
            if len(fields) == 3:
                if fields[2].strip().lower() != "offaxis":
                    raise fail(f"{fields[2]!r} is not 'offaxis'")
                args += (True,)
        elif kind == "orbit" and len(fields) == 2:
            args = (num(fields[0], int), num(fields[1]))
        elif kind in ("sphere", "hemisphere") and 1 <= len(fields) <= 2:
            args = (num(fields[0], int), num(fields[1]) if len(fields) > 1 else None)
        elif kind == "quilt" and 1 <= len(fields) <= 2:
            args = (num(fields[0], int), num(fields[1]) if len(fields) > 1 else 35.0)
        elif kind == "frames" and 1 <= len(fields) <= 3:
            fps = num(fields[1]) if len(fields) > 1 and fields[1].strip() else None
            shutter = num(fields[2]) if len(fields) > 2 else 0.5
            args = (num(fields[0], int), fps, shutter)
        elif kind in RIG_SYNTAX:
            raise fail("wrong number of fields")
        else:
            raise fail(f"unknown rig {kind!r}")
        _RIGS[kind][0](*args)
        return Rig(spec, kind, args)

    @property
    def uses_target(self) -> bool:
        """Whether the rig turns about the target or frames the focal plane through it."""
        return self.kind in TARGET_RIGS or (self.kind == "grid" and len(self.args) > 3)

    def build(
        self,
        base: Observer,
        camera_path=None,
        target: Vec3 | None = None,
        time_range: tuple[float, float] | None = None,
    ) -> list[Observer]:
        """The observers around ``base``; ``camera_path`` (a function of time
        returning an Observer pose) moves the camera of a ``frames`` rig, and
        ``time_range`` (an imported animation's) sets when its frames are;
        ``target`` is the point the rigs of :attr:`uses_target` turn about (None:
        ``base.target``)."""
        make = _RIGS[self.kind][1]
        if self.kind == "frames":
            return make(base, *self.args, camera_path=camera_path, time_range=time_range)
        if self.uses_target:
            return make(base, *self.args, target=target)
        return make(base, *self.args)


#: Each rig's check of its arguments and its builder.
_RIGS = {
    "single": (_check_single, rig_single),
    "stereo": (_check_stereo, rig_stereo),
    "grid": (_check_grid, rig_grid),
    "orbit": (_check_orbit, rig_orbit),
    "sphere": (_check_sphere, rig_sphere),
    "hemisphere": (_check_hemisphere, rig_hemisphere),
    "quilt": (_check_quilt, rig_quilt),
    "frames": (_check_frames, rig_frames),
}


def parse_rig(
    spec: str, base: Observer, camera_path=None, target: Vec3 | None = None
) -> list[Observer]:
    """Build the observers of a rig spec such as ``grid:3x3:0.05`` around ``base``."""
    return Rig.parse(spec).build(base, camera_path, target)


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
