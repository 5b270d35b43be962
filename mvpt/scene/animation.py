"""Animation: keyframed rigid motion, deforming meshes and camera paths.

Pure host-side data plus the code that writes it into a loaded Mitsuba scene.

* :class:`Track` moves one shape (by Mitsuba id) rigidly: per key a translation,
  an axis-angle rotation and a scale, all about a pivot (default: the centre of
  the shape's bounding box at load time), applied *on top of* the loaded
  geometry.  Area emitters attached to the shape move with it.
* :class:`MeshSequence` deforms one mesh: per-vertex linear interpolation
  between mesh files of the scene mesh's topology.  The files hold world-space
  positions (the scene mesh should be loaded from the first file without a
  ``to_world``).  A track on the same id is applied after the deformation.
* :class:`CameraPath` moves the camera: origin, target, up (and fov) lerp.
* Imported animations (glTF, USD) come as functions of time, evaluated by their
  importer: :class:`MatrixTrack` (a shape's world matrix), :class:`VertexTrack`
  (a mesh's world-space vertex positions: skinning, morph targets, sampled
  points) and :class:`CameraTrack` (a camera's pose).

Every track is constant outside its keys (the first/last key holds).
:meth:`Animation.bind` checks an animation against a scene and returns a
:class:`BoundAnimation` whose :meth:`~BoundAnimation.set_time` poses the scene
at time ``t`` and :meth:`~BoundAnimation.restore` puts it back as loaded.

Job files (``mvpt.job``) describe animations like this::

    [[animation]]                  # one rigid track per table
    id = "cube-rotating"
    interpolation = "slerp"        # or "linear" (default)
    pivot = [0.4, -0.65, -0.2]     # optional
    keys = [ { t = 0.0, rotate = [0, 1, 0, 0] }, { t = 1.0, rotate = [0, 1, 0, 180] } ]

    [[deform]]                     # a deforming mesh
    id = "cloth"
    files = ["cloth_000.obj", "cloth_001.obj"]   # relative to the job file
    times = [0.0, 1.0]

    [[camera_path]]                # one camera key per table
    t = 0.0
    origin = [0, 0, 3.9]
    target = [0, 0, 0]
    up = [0, 1, 0]                 # optional
    fov = 40                       # optional (else the base camera's)
"""

from __future__ import annotations

import bisect
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import MvptError
from ..observers import Observer
from ..values import as_float, as_str, as_table, as_vec3, bad_type, check_keys, rekey
from .meshes import transform_points

if TYPE_CHECKING:  # pragma: no cover
    import mitsuba as mi

Vec3 = tuple[float, float, float]
INTERPOLATIONS = ("linear", "slerp")
MESH_FORMATS = {".obj": "obj", ".ply": "ply"}


# ---------------------------------------------------------------------------
# Interpolation helpers
# ---------------------------------------------------------------------------


def _segment(times: list[float], t: float) -> tuple[int, int, float]:
    """Keys ``(i, j)`` around ``t`` and the fraction ``u`` from i to j (clamped)."""
    if t <= times[0]:
        return 0, 0, 0.0
    if t >= times[-1]:
        return len(times) - 1, len(times) - 1, 0.0
    j = bisect.bisect_right(times, t)  # times[j-1] <= t < times[j]
    i = j - 1
    return i, j, (t - times[i]) / (times[j] - times[i])


def _lerp(a, b, u: float) -> np.ndarray:
    return (1.0 - u) * np.asarray(a, dtype=np.float64) + u * np.asarray(b, dtype=np.float64)


def _check_increasing(times: list[float], key: str) -> None:
    for i in range(1, len(times)):
        if not times[i] > times[i - 1]:
            raise MvptError(
                f"times must increase: {times[i]} follows {times[i - 1]}", key=key.format(i=i)
            )


def axis_angle_matrix(axis, degrees: float) -> np.ndarray:
    """3x3 rotation by ``degrees`` about ``axis`` (right-handed, as Mitsuba's rotate).

    Rodrigues: R = cos(a) I + sin(a) [k]x + (1 - cos(a)) k k^T, with k = axis / |axis|.
    """
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    a = math.radians(degrees)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return math.cos(a) * np.eye(3) + math.sin(a) * kx + (1 - math.cos(a)) * np.outer(k, k)


def quaternion(axis, degrees: float) -> np.ndarray:
    """Unit quaternion (w, x, y, z) = (cos(a/2), sin(a/2) k) of an axis-angle rotation."""
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    h = 0.5 * math.radians(degrees)
    return np.array([math.cos(h), *(math.sin(h) * k)])


def quaternion_matrix(q) -> np.ndarray:
    """3x3 rotation of a unit quaternion (w, x, y, z)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def slerp(q0, q1, u: float) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions along the shorter arc.

    slerp(q0, q1, u) = sin((1-u) w) / sin(w) q0 + sin(u w) / sin(w) q1, cos(w) = q0 . q1.
    A negative dot product flips q1 (q and -q are the same rotation), so the
    rotation takes the shorter way; an exact half turn keeps the key's sign.
    """
    q0, q1 = np.asarray(q0, dtype=np.float64), np.asarray(q1, dtype=np.float64)
    d = float(np.dot(q0, q1))
    if d < 0.0:
        q1, d = -q1, -d
    if d > 0.9995:  # nearly equal: lerp and renormalise (sin(w) ~ 0)
        q = _lerp(q0, q1, u)
        return q / np.linalg.norm(q)
    w = math.acos(d)
    return (math.sin((1 - u) * w) * q0 + math.sin(u * w) * q1) / math.sin(w)


# ---------------------------------------------------------------------------
# Rigid tracks
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Keyframe:
    """One key of a rigid transform track; ``rotate`` is (axis x, y, z, degrees)."""

    t: float
    translate: Vec3 = (0.0, 0.0, 0.0)
    rotate: tuple[float, float, float, float] = (0.0, 1.0, 0.0, 0.0)
    scale: Vec3 = (1.0, 1.0, 1.0)


@dataclass(frozen=True)
class Track:
    """Rigid motion of one shape (by Mitsuba id), applied on top of its loaded geometry.

    ``interpolation``: ``"linear"`` lerps translate, scale, rotation axis and
    angle (spins beyond 180 degrees work); ``"slerp"`` slerps the rotation's
    quaternion (shorter arc).  ``pivot`` defaults to the centre of the shape's
    bounding box at load time (filled in by :meth:`Animation.bind`).
    """

    id: str
    keys: tuple[Keyframe, ...]
    interpolation: str = "linear"
    pivot: Vec3 | None = None

    def __post_init__(self):
        if not self.keys:
            raise MvptError("a track needs at least one key", key="keys")
        if self.interpolation not in INTERPOLATIONS:
            raise MvptError(
                f"unknown interpolation {self.interpolation!r}; use one of "
                + ", ".join(INTERPOLATIONS),
                key="interpolation",
            )
        _check_increasing([k.t for k in self.keys], "keys[{i}].t")
        for i, k in enumerate(self.keys):
            if np.linalg.norm(np.asarray(k.rotate[:3], dtype=float)) == 0.0:
                raise MvptError(
                    "rotation axis is zero; give e.g. [0, 1, 0, DEG]", key=f"keys[{i}].rotate"
                )

    def transform(self, t: float, pivot=None) -> np.ndarray:
        """The 4x4 world-space transform at time ``t`` (constant outside the keys).

        M = T(p + translate) R S T(-p): scale and rotate about the pivot p, then
        translate.  ``pivot`` is used when the track has none (default: origin).
        """
        i, j, u = _segment([k.t for k in self.keys], t)
        a, b = self.keys[i], self.keys[j]
        translate = _lerp(a.translate, b.translate, u)
        scale = _lerp(a.scale, b.scale, u)
        if self.interpolation == "slerp":
            q = slerp(
                quaternion(a.rotate[:3], a.rotate[3]), quaternion(b.rotate[:3], b.rotate[3]), u
            )
            rot = quaternion_matrix(q)
        else:
            axis = _lerp(a.rotate[:3], b.rotate[:3], u)
            if np.linalg.norm(axis) < 1e-12:  # opposite axes cancel halfway
                axis = np.asarray(a.rotate[:3], dtype=np.float64)
            rot = axis_angle_matrix(axis, (1 - u) * a.rotate[3] + u * b.rotate[3])
        p = np.asarray(
            self.pivot if self.pivot is not None else (pivot if pivot is not None else (0, 0, 0)),
            dtype=np.float64,
        )
        m = np.eye(4)
        m[:3, :3] = rot * scale[None, :]  # R S
        m[:3, 3] = p + translate - m[:3, :3] @ p
        return m


# ---------------------------------------------------------------------------
# Deforming meshes and camera paths
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class MeshSequence:
    """A deforming mesh: per-vertex lerp between mesh files (OBJ or PLY) at ``times``."""

    id: str
    files: tuple[str, ...]
    times: tuple[float, ...]

    def __post_init__(self):
        if not self.files:
            raise MvptError("a mesh sequence needs at least one file", key="files")
        if len(self.files) != len(self.times):
            raise MvptError(
                f"has {len(self.times)} times for {len(self.files)} files; give one time per file",
                key="times",
            )
        _check_increasing(list(self.times), "times[{i}]")
        for i, f in enumerate(self.files):
            if Path(f).suffix.lower() not in MESH_FORMATS:
                raise MvptError(f"{f} is not an .obj or .ply file", key=f"files[{i}]")


@dataclass(frozen=True)
class CameraKey:
    """One key of a camera path; ``fov`` None keeps the base camera's."""

    t: float
    origin: Vec3
    target: Vec3
    up: Vec3 = (0.0, 1.0, 0.0)
    fov: float | None = None


@dataclass(frozen=True)
class CameraPath:
    """A keyframed camera: origin, target, up and fov interpolate linearly."""

    keys: tuple[CameraKey, ...]

    def __post_init__(self):
        if not self.keys:
            raise MvptError("a camera path needs at least one key", key="camera_path")
        _check_increasing([k.t for k in self.keys], "camera_path[{i}].t")

    def at(self, base: Observer, t: float) -> Observer:
        """``base`` posed at time ``t`` (film, lens, shutter and name stay the base's)."""
        i, j, u = _segment([k.t for k in self.keys], t)
        a, b = self.keys[i], self.keys[j]
        fa = base.fov if a.fov is None else a.fov
        fb = base.fov if b.fov is None else b.fov
        return replace(
            base,
            origin=_vec(_lerp(a.origin, b.origin, u)),
            target=_vec(_lerp(a.target, b.target, u)),
            up=_vec(_lerp(a.up, b.up, u)),
            fov=float((1 - u) * fa + u * fb),
        )


# ---------------------------------------------------------------------------
# Imported animations: functions of time evaluated by their importer
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class MatrixTrack:
    """A mesh moved by its world matrix M(t) (glTF node channels, USD xform samples).

    The loaded vertices are world-space points transformed once by ``rest``;
    at time t they become p' = M(t) rest^-1 p.  ``times``: the key times (the
    animation's time range), increasing.
    """

    id: str
    matrix: Callable[[float], np.ndarray]  # t -> 4x4 object-to-world
    rest: np.ndarray  # 4x4: the matrix the loaded vertices were transformed with
    times: tuple[float, ...]

    def __post_init__(self):
        _check_times(self.times)

    def transform(self, t: float) -> np.ndarray:
        """The 4x4 world-space motion at ``t``: M(t) rest^-1."""
        return np.asarray(self.matrix(t), dtype=np.float64) @ np.linalg.inv(self.rest)


@dataclass(frozen=True)
class VertexTrack:
    """A deforming mesh: its world-space vertex positions (N x 3) as a function of time
    (glTF skinning and morph targets, USD time-sampled points); the loaded mesh's
    topology.  A :class:`MatrixTrack` or :class:`Track` on the same id applies after."""

    id: str
    positions: Callable[[float], np.ndarray]  # t -> (N, 3) world space
    times: tuple[float, ...]

    def __post_init__(self):
        _check_times(self.times)


@dataclass(frozen=True)
class CameraTrack:
    """An imported camera's pose as a function of time: t -> (origin, target, up, fov
    in degrees or None to keep the base camera's); film, lens, shutter stay the base's."""

    pose: Callable[[float], tuple]
    times: tuple[float, ...]

    def __post_init__(self):
        _check_times(self.times)

    @property
    def keys(self) -> tuple:  # key times, as CameraPath's keys give them (time_range)
        return tuple(CameraKey(t, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)) for t in self.times)

    def at(self, base: Observer, t: float) -> Observer:
        origin, target, up, fov = self.pose(t)
        fov = base.fov if fov is None else float(fov)
        return replace(base, origin=_vec(origin), target=_vec(target), up=_vec(up), fov=fov)


def _check_times(times: tuple[float, ...]) -> None:
    if not times:
        raise MvptError("an imported animation track needs at least one key time", key="times")
    _check_increasing(list(times), "times[{i}]")


def _vec(a) -> Vec3:
    return (float(a[0]), float(a[1]), float(a[2]))


# ---------------------------------------------------------------------------
# Animation and its binding to a scene
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Animation:
    """Everything that moves: rigid tracks, deforming meshes, a camera path."""

    tracks: tuple[Track, ...] = ()
    meshes: tuple[MeshSequence, ...] = ()
    camera: CameraPath | CameraTrack | None = None
    #: Imported animations (glTF, USD): matrix and vertex tracks.
    imported: tuple[MatrixTrack | VertexTrack, ...] = ()

    @property
    def is_static(self) -> bool:
        """True when no geometry moves (a camera path alone does not move geometry)."""
        return not self.tracks and not self.meshes and not self.imported

    def time_range(self) -> tuple[float, float] | None:
        """(first, last) key time over all tracks, meshes and the camera; None if none."""
        times = [k.t for tr in self.tracks for k in tr.keys]
        times += [t for m in self.meshes for t in m.times]
        times += [t for tr in self.imported for t in tr.times]
        times += [k.t for k in self.camera.keys] if self.camera else []
        return (min(times), max(times)) if times else None

    def bind(self, scene: mi.Scene) -> BoundAnimation:
        """Check the animation against ``scene`` and remember its parameters as loaded."""
        return BoundAnimation(self, scene)


class BoundAnimation:
    """An :class:`Animation` attached to one scene: poses it at a time, restores it.

    Meshes (shapes with ``vertex_positions``) get new vertex positions (Mitsuba
    recomputes their normals); other shapes with a ``to_world`` parameter
    (rectangle, sphere, disk, ...) get a new ``to_world``.
    """

    def __init__(self, animation: Animation, scene: mi.Scene):
        import mitsuba as mi

        self.animation = animation
        self.scene = scene
        self.params = mi.traverse(scene)
        self._seconds = 0.0
        shapes = {s.id(): s for s in scene.shapes() if s.id()}

        def shape(sid: str, key: str):
            if sid not in shapes:
                known = ", ".join(sorted(shapes)) or "none"
                raise MvptError(
                    f"no shape with id {sid!r} in the scene; shape ids are: {known} "
                    "(Mitsuba merges shapes that share a BSDF into one mesh unless loaded "
                    "with optimize=False)",
                    key=key,
                )
            return shapes[sid]

        # id -> original float32 vertex positions (N x 3) / normals / to_world.
        self._positions: dict[str, np.ndarray] = {}
        self._normals: dict[str, np.ndarray] = {}
        self._to_world: dict[str, Any] = {}
        self._pivots: dict[str, np.ndarray] = {}
        self._tracks: dict[str, Track] = {}
        self._frames: dict[str, tuple[MeshSequence, list[np.ndarray]]] = {}

        for i, tr in enumerate(animation.tracks):
            sh = shape(tr.id, f"animation[{i}].id")
            if tr.id in self._tracks:
                raise MvptError(f"shape {tr.id!r} has two tracks", key=f"animation[{i}].id")
            self._tracks[tr.id] = tr
            box = sh.bbox()
            self._pivots[tr.id] = 0.5 * (np.array(box.min, float) + np.array(box.max, float))
            if not self._remember_positions(tr.id):
                if f"{tr.id}.to_world" not in self.params:
                    raise MvptError(
                        f"shape {tr.id!r} ({sh.class_name()}) has neither vertex_positions "
                        "nor to_world parameters; it cannot be moved",
                        key=f"animation[{i}].id",
                    )
                self._to_world[tr.id] = mi.Transform4f(self.params[f"{tr.id}.to_world"])
                # Dr.Jit bakes such a shape's transform into the kernels: every
                # time step then recompiles them (a mesh is much faster).
                warnings.warn(
                    f"shape {tr.id!r} moves through its to_world transform, which recompiles "
                    "the kernels at every time step; a mesh (obj, ply, cube) moves fast",
                    stacklevel=2,
                )

        for i, seq in enumerate(animation.meshes):
            shape(seq.id, f"deform[{i}].id")
            if seq.id in self._frames:
                raise MvptError(f"mesh {seq.id!r} has two sequences", key=f"deform[{i}].id")
            if not self._remember_positions(seq.id):
                raise MvptError(f"shape {seq.id!r} is not a mesh", key=f"deform[{i}].id")
            n = len(self._positions[seq.id])
            faces = len(self.params[f"{seq.id}.faces"]) // 3
            frames = []
            for j, f in enumerate(seq.files):
                v, nf = _read_mesh(f, f"deform[{i}].files[{j}]")
                if len(v) != n or nf != faces:
                    raise MvptError(
                        f"{f} has {len(v)} vertices and {nf} faces but mesh {seq.id!r} has "
                        f"{n} vertices and {faces} faces; every file needs the mesh's topology",
                        key=f"deform[{i}].files[{j}]",
                    )
                frames.append(v)
            self._frames[seq.id] = (seq, frames)

        #: Imported tracks by mesh id: the vertex function, the matrix function.
        self._vertex_tracks: dict[str, VertexTrack] = {}
        self._matrix_tracks: dict[str, MatrixTrack] = {}
        for i, tr in enumerate(animation.imported):
            key = f"imported[{i}].id"
            shape(tr.id, key)
            if not self._remember_positions(tr.id):
                raise MvptError(f"shape {tr.id!r} is not a mesh; it cannot be moved", key=key)
            vertices = isinstance(tr, VertexTrack)
            kind = self._vertex_tracks if vertices else self._matrix_tracks
            other = self._frames if vertices else self._tracks  # the same kind, from TOML
            if tr.id in kind or tr.id in other:
                what = "deformations" if vertices else "rigid tracks"
                raise MvptError(f"shape {tr.id!r} has two {what}", key=key)
            kind[tr.id] = tr

    def _remember_positions(self, sid: str) -> bool:
        key = f"{sid}.vertex_positions"
        if key not in self.params:
            return False
        if sid not in self._positions:
            self._positions[sid] = np.array(self.params[key], dtype=np.float32).reshape(-1, 3)
            nkey = f"{sid}.vertex_normals"
            if nkey in self.params and len(self.params[nkey]) > 0:
                self._normals[sid] = np.array(self.params[nkey], dtype=np.float32)
        return True

    def set_time(self, t: float) -> None:
        """Pose every animated shape at time ``t``, then one ``params.update()``."""
        import drjit as dr
        import mitsuba as mi

        start = time.perf_counter()
        for sid, original in self._positions.items():
            if sid in self._frames:
                seq, frames = self._frames[sid]
                i, j, u = _segment(list(seq.times), t)
                v = _lerp(frames[i], frames[j], u)  # per-vertex (1-u) P_i + u P_j
            elif sid in self._vertex_tracks:
                v = np.asarray(self._vertex_tracks[sid].positions(t), dtype=np.float64)
                if v.shape != original.shape:
                    raise MvptError(
                        f"the vertex track of mesh {sid!r} gives {v.shape} positions at t={t}, "
                        f"the mesh has {original.shape}"
                    )
            else:
                v = original.astype(np.float64)
            if sid in self._tracks:
                v = transform_points(self._tracks[sid].transform(t, self._pivots[sid]), v)
            elif sid in self._matrix_tracks:
                v = transform_points(self._matrix_tracks[sid].transform(t), v)  # M(t) rest^-1
            self.params[f"{sid}.vertex_positions"] = mi.Float(v.astype(np.float32).ravel())
        for sid, original in self._to_world.items():
            m = self._tracks[sid].transform(t, self._pivots[sid])
            self.params[f"{sid}.to_world"] = mi.Transform4f(m.astype(np.float32)) @ original
        self.params.update()
        dr.sync_thread()
        self._seconds += time.perf_counter() - start

    def restore(self) -> None:
        """Put every animated parameter back exactly as loaded (then ``params.update()``).

        Vertex positions and normals are bit-exact; for ``to_world`` the matrix is
        exact, its inverse Mitsuba recomputes (last-bit differences).
        """
        import mitsuba as mi

        for sid, v in self._positions.items():
            self.params[f"{sid}.vertex_positions"] = mi.Float(v.ravel())
            if sid in self._normals:  # set too, else Mitsuba recomputes them
                self.params[f"{sid}.vertex_normals"] = mi.Float(self._normals[sid])
        for sid, m in self._to_world.items():
            self.params[f"{sid}.to_world"] = mi.Transform4f(m)
        self.params.update()

    def seconds_spent(self) -> float:
        """Total wall time spent in :meth:`set_time` so far."""
        return self._seconds


def _read_mesh(filename: str, key: str) -> tuple[np.ndarray, int]:
    """Vertex positions (N x 3, float64) and face count of an OBJ / PLY file."""
    import mitsuba as mi

    fmt = MESH_FORMATS.get(Path(filename).suffix.lower())
    if fmt is None:
        raise MvptError(f"{filename} is not an .obj or .ply file", key=key)
    if not Path(filename).is_file():
        raise MvptError(f"mesh file {filename} does not exist", key=key)
    try:
        mesh = mi.load_dict({"type": fmt, "filename": str(filename)})
    except RuntimeError as e:
        raise MvptError(f"cannot load {filename}: {' '.join(str(e).split())}", key=key) from None
    p = mi.traverse(mesh)
    v = np.array(p["vertex_positions"], dtype=np.float64).reshape(-1, 3)
    return v, len(p["faces"]) // 3


# ---------------------------------------------------------------------------
# Job TOML
# ---------------------------------------------------------------------------

TRACK_KEYS = ("id", "interpolation", "pivot", "keys")
KEYFRAME_KEYS = ("t", "translate", "rotate", "scale")
DEFORM_KEYS = ("id", "files", "times")
CAMERA_KEYS = ("t", "origin", "target", "up", "fov")


def parse_animation(
    table: dict | list, source: str | None, folder: str | Path | None = None
) -> Animation:
    """An :class:`Animation` from job TOML.

    ``table`` is either the job's top-level table (its ``animation``, ``deform``
    and ``camera_path`` arrays are read) or just the ``[[animation]]`` array.
    Mesh files resolve from ``folder`` (default: the folder of ``source``).
    Errors name the TOML path, e.g. ``animation[0].keys[2].t``.
    """
    if isinstance(table, list):
        table = {"animation": table}
    folder = Path(folder) if folder is not None else (Path(source).parent if source else Path())

    def array(name: str) -> list:
        value = table.get(name, [])
        if not isinstance(value, list):
            raise bad_type(value, f"an array of [[{name}]] tables", name, source)
        return value

    def vec(value, n: int, key: str) -> tuple:
        if n == 3:
            return as_vec3(value, key, source)
        if isinstance(value, list) and len(value) == n:
            return tuple(as_float(v, f"{key}[{j}]", source) for j, v in enumerate(value))
        raise bad_type(value, f"{n} numbers [axis x, y, z, degrees]", key, source)

    def build(cls, prefix: str, **kw):
        """Construct ``cls``; its own checks get ``prefix`` and ``source`` added."""
        try:
            return cls(**kw)
        except MvptError as e:
            raise rekey(e, prefix, source) from None

    tracks = []
    for i, tr in enumerate(array("animation")):
        key = f"animation[{i}]"
        tr = as_table(tr, key, source)
        check_keys(tr, TRACK_KEYS, f"{key}.", source)
        if "id" not in tr or "keys" not in tr:
            missing = "id" if "id" not in tr else "keys"
            raise MvptError("is missing", key=f"{key}.{missing}", source=source)
        raw_keys = tr["keys"]
        if not isinstance(raw_keys, list) or not raw_keys:
            raise bad_type(raw_keys, "a non-empty array of keys", f"{key}.keys", source)
        keys = []
        for j, k in enumerate(raw_keys):
            kk = f"{key}.keys[{j}]"
            k = as_table(k, kk, source)
            check_keys(k, KEYFRAME_KEYS, f"{kk}.", source)
            if "t" not in k:
                raise MvptError("is missing", key=f"{kk}.t", source=source)
            values: dict[str, Any] = {"t": as_float(k["t"], f"{kk}.t", source)}
            for name, n in (("translate", 3), ("rotate", 4), ("scale", 3)):
                if name in k:
                    values[name] = vec(k[name], n, f"{kk}.{name}")
            keys.append(Keyframe(**values))
        pivot = vec(tr["pivot"], 3, f"{key}.pivot") if "pivot" in tr else None
        interp = as_str(tr.get("interpolation", "linear"), f"{key}.interpolation", source)
        tracks.append(
            build(
                Track,
                f"{key}.",
                id=as_str(tr["id"], f"{key}.id", source),
                keys=tuple(keys),
                interpolation=interp,
                pivot=pivot,
            )
        )

    meshes = []
    for i, d in enumerate(array("deform")):
        key = f"deform[{i}]"
        d = as_table(d, key, source)
        check_keys(d, DEFORM_KEYS, f"{key}.", source)
        for required in DEFORM_KEYS:
            if required not in d:
                raise MvptError("is missing", key=f"{key}.{required}", source=source)
        files, times = d["files"], d["times"]
        if not isinstance(files, list):
            raise bad_type(files, "an array of mesh file names", f"{key}.files", source)
        if not isinstance(times, list):
            raise bad_type(times, "an array of times", f"{key}.times", source)
        paths = []
        for j, f in enumerate(files):
            p = Path(as_str(f, f"{key}.files[{j}]", source)).expanduser()
            p = p if p.is_absolute() else folder / p
            if not p.is_file():
                raise MvptError(
                    f"mesh file {p} does not exist", key=f"{key}.files[{j}]", source=source
                )
            paths.append(str(p))
        seq = build(
            MeshSequence,
            f"{key}.",
            id=as_str(d["id"], f"{key}.id", source),
            files=tuple(paths),
            times=tuple(as_float(t, f"{key}.times[{j}]", source) for j, t in enumerate(times)),
        )
        meshes.append(seq)

    camera = None
    cam_keys = []
    for i, c in enumerate(array("camera_path")):
        key = f"camera_path[{i}]"
        c = as_table(c, key, source)
        check_keys(c, CAMERA_KEYS, f"{key}.", source)
        for required in ("t", "origin", "target"):
            if required not in c:
                raise MvptError("is missing", key=f"{key}.{required}", source=source)
        values = {"t": as_float(c["t"], f"{key}.t", source)}
        for name in ("origin", "target", "up"):
            if name in c:
                values[name] = as_vec3(c[name], f"{key}.{name}", source)
        if "fov" in c:
            values["fov"] = as_float(c["fov"], f"{key}.fov", source)
        cam_keys.append(CameraKey(**values))
    if cam_keys:
        camera = build(CameraPath, "", keys=tuple(cam_keys))
    return Animation(tuple(tracks), tuple(meshes), camera)
