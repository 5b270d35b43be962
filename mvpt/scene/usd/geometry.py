"""UsdGeomMesh (and the Cube and Sphere gprims) as triangle meshes in world space.

A mesh prim is read once at the rest time (:class:`Topology`): its points, its
faces fan-triangulated (face (v0 .. v(n-1)) -> (v0, vi, vi+1)), holes left
out, and the winding flipped where the prim is ``leftHanded`` or its
local-to-world mirrors (det < 0), so that Mitsuba's geometric normal is the
USD front side.  :func:`build_piece` makes one Mitsuba mesh of a set of its
triangles (the whole mesh, or one material GeomSubset): primvars are looked
up by interpolation (constant, uniform, vertex/varying, faceVarying, indexed or
not) per face corner, and corners that share a point but differ in a
primvar become separate vertices.  Positions are world space (the rest time's
local-to-world M), normals transform by M^-T (:mod:`mvpt.scene.meshes`, which
also makes the ``mi.Mesh``).  Without authored normals a
``subdivisionScheme = "none"`` mesh is flat shaded (Mitsuba's face normals); a
subdivision surface is rendered as its control cage with smooth normals
(area-weighted face normals per point).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...errors import MvptError
from ..meshes import front_faces, transform_normals, transform_points, unit

#: Latitude rings and longitude segments of a tessellated Sphere gprim.
SPHERE_RINGS, SPHERE_SEGMENTS = 32, 64


@dataclass
class Primvar:
    """A primvar's values and, per face corner, the index of its value there."""

    values: np.ndarray  # (M, C)
    keys: np.ndarray  # (corners,) int64 into values
    interpolation: str


@dataclass
class Topology:
    """A mesh prim at the rest time: local points, triangles as face corners."""

    path: str
    points: np.ndarray  # (N, 3) float64, local space
    corner_point: np.ndarray  # (C,) int64: the point of each face corner
    corner_face: np.ndarray  # (C,) int64: the face of each corner
    triangles: np.ndarray  # (T, 3) int64: corners, winding = USD front side
    triangle_face: np.ndarray  # (T,) int64
    face_count: int
    subdivided: bool  # subdivisionScheme != "none"
    normals: Primvar | None  # authored normals (local space)
    world: np.ndarray  # 4x4 local-to-world at rest
    point_normals: np.ndarray | None = None  # smooth normals per point (subdivided meshes)


@dataclass
class Piece:
    """One Mitsuba mesh: world-space vertices, triangles, optional attributes."""

    id: str
    path: str
    positions: np.ndarray  # (V, 3) float32
    faces: np.ndarray  # (F, 3) uint32
    normals: np.ndarray | None  # (V, 3) float32
    uvs: np.ndarray | None  # (V, 2) float32 (USD st: t up)
    colors: np.ndarray | None  # (V, 3) float32 displayColor where it varies
    point_of_vertex: np.ndarray  # (V,) int64: the prim point of each vertex


def read_topology(prim, world: np.ndarray, code: float, source: str, fallbacks) -> Topology | None:
    """A UsdGeomMesh, Cube or Sphere prim as a :class:`Topology` (None: nothing to draw)."""
    from pxr import Usd, UsdGeom

    path = str(prim.GetPath())
    time = Usd.TimeCode(code)
    type_name = prim.GetTypeName()
    holes = np.zeros(0, dtype=np.int64)
    if type_name == "Cube":
        points, counts, indices, normals = _cube(float(UsdGeom.Cube(prim).GetSizeAttr().Get(time)))
        subdivided, left = False, False
    elif type_name == "Sphere":
        r = float(UsdGeom.Sphere(prim).GetRadiusAttr().Get(time))
        points, counts, indices, normals = _sphere(r)
        subdivided, left = False, False
        fallbacks.add(f"Sphere tessellated ({SPHERE_SEGMENTS} x {SPHERE_RINGS} faces)", path)
    else:
        mesh = UsdGeom.Mesh(prim)
        points = _array(mesh.GetPointsAttr().Get(time), 3)
        counts = _array(mesh.GetFaceVertexCountsAttr().Get(time), 0).astype(np.int64)
        indices = _array(mesh.GetFaceVertexIndicesAttr().Get(time), 0).astype(np.int64)
        scheme = mesh.GetSubdivisionSchemeAttr().Get()
        subdivided = scheme != UsdGeom.Tokens.none
        if subdivided:
            fallbacks.add(
                f"subdivisionScheme {scheme!r} is not subdivided: its control cage is rendered",
                path,
            )
        left = mesh.GetOrientationAttr().Get() == UsdGeom.Tokens.leftHanded
        normals = _normals(prim, mesh, time)
        _check(path, source, points, counts, indices)
        holes = _array(mesh.GetHoleIndicesAttr().Get(time), 0).astype(np.int64)
    if len(points) == 0 or len(counts) == 0:
        return None

    face_count = len(counts)
    corner_face = np.repeat(np.arange(face_count), counts)
    corner_point = indices
    keep = counts >= 3
    if (~keep).any():
        fallbacks.add(f"{int((~keep).sum())} faces of fewer than 3 vertices left out", path)
    keep[holes[(holes >= 0) & (holes < face_count)]] = False
    # Fan triangulation: face f (corners o .. o + n - 1) -> (o, o + k + 1, o + k + 2).
    ntri = np.where(keep, counts - 2, 0)
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    triangle_face = np.repeat(np.arange(face_count), ntri)
    k = np.arange(int(ntri.sum())) - np.repeat(np.cumsum(ntri) - ntri, ntri)
    first = offsets[triangle_face]
    triangles = front_faces(np.stack([first, first + k + 1, first + k + 2], axis=1), world, left)
    topo = Topology(
        path=path,
        points=points,
        corner_point=corner_point,
        corner_face=corner_face,
        triangles=triangles,
        triangle_face=triangle_face,
        face_count=face_count,
        subdivided=subdivided,
        normals=None,
        world=world,
    )
    if normals is not None:
        n = normals
        topo.normals = _per_corner(topo, n.values, n.interpolation, n.indices, n.name, fallbacks)
    return topo


def primvar(topo: Topology, pv, fallbacks, components: int) -> Primvar | None:
    """A UsdGeomPrimvar of ``topo`` per face corner (None: absent or not usable)."""

    if not pv or not pv.HasValue():
        return None
    values = _array(pv.Get(), components)
    if len(values) == 0:
        return None
    interp = pv.GetInterpolation()
    indices = _array(pv.GetIndices(), 0).astype(np.int64) if pv.IsIndexed() else None
    return _per_corner(topo, values, interp, indices, str(pv.GetAttr().GetPath()), fallbacks)


def constant(topo: Topology, value) -> Primvar:
    """One value at every face corner."""
    values = np.asarray(value, dtype=np.float64).reshape(1, -1)
    return Primvar(values, np.zeros(len(topo.corner_point), dtype=np.int64), "constant")


def area(topo: Topology) -> float:
    """The mesh's world-space surface area (its triangles at rest)."""
    m = topo.world
    p = topo.points[topo.corner_point[topo.triangles]] @ m[:3, :3].T  # (T, 3, 3)
    return float(0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum())


def build_piece(
    topo: Topology,
    mesh_id: str,
    path: str,
    triangle_mask: np.ndarray | None,
    uvs: Primvar | None,
    colors: Primvar | None,
) -> Piece | None:
    """The Mitsuba mesh of ``topo``'s triangles where ``triangle_mask`` (all: None)."""
    tris = topo.triangles if triangle_mask is None else topo.triangles[triangle_mask]
    if len(tris) == 0:
        return None
    used = np.zeros(len(topo.corner_point), dtype=bool)
    used[tris.ravel()] = True
    corners = np.flatnonzero(used)  # the face corners these triangles use, in order
    # A vertex per distinct (point, normal, uv, colour) of the corners used.
    columns = [topo.corner_point[corners]]
    for pv in (topo.normals, uvs, colors):
        if pv is not None and pv.interpolation != "constant":
            columns.append(pv.keys[corners])
    keys = np.stack(columns, axis=1)
    _, first, inverse = np.unique(_row_keys(keys), return_index=True, return_inverse=True)
    unique = keys[first]
    vertex_of_corner = np.empty(int(corners.max()) + 1, dtype=np.int64)
    vertex_of_corner[corners] = inverse.ravel()
    rep = corners[first]  # a corner of each vertex
    faces = vertex_of_corner[tris]

    m = topo.world
    point_of_vertex = unique[:, 0]
    positions = transform_points(m, topo.points[point_of_vertex])
    normals = None
    if topo.normals is not None:
        normals = transform_normals(m, topo.normals.values[topo.normals.keys[rep]])
    elif topo.subdivided:
        normals = _smooth_normals(topo)[point_of_vertex]
    return Piece(
        id=mesh_id,
        path=path,
        positions=positions.astype(np.float32),
        faces=faces.astype(np.uint32),
        normals=None if normals is None else normals.astype(np.float32),
        uvs=None if uvs is None else uvs.values[uvs.keys[rep]].astype(np.float32),
        colors=None if colors is None else colors.values[colors.keys[rep]].astype(np.float32),
        point_of_vertex=point_of_vertex,
    )


def world_positions(piece: Piece, points: np.ndarray, world: np.ndarray) -> np.ndarray:
    """``piece``'s vertices for the prim's local ``points`` moved by ``world``."""
    return transform_points(world, np.asarray(points, dtype=np.float64)[piece.point_of_vertex])


def points_at(prim, code: float) -> np.ndarray:
    """A mesh prim's local points at time code ``code``."""
    from pxr import Usd, UsdGeom

    return _array(UsdGeom.Mesh(prim).GetPointsAttr().Get(Usd.TimeCode(code)), 3)


# ---------------------------------------------------------------------------


def _array(value, components: int) -> np.ndarray:
    """A Vt array as NumPy: (N, components), or (N,) for components 0."""
    if value is None:
        return np.zeros((0, components) if components else (0,))
    a = np.asarray(value, dtype=np.float64 if components else np.int64)
    if components:
        a = a.reshape(-1, components)
    return a


def _check(path: str, source: str, points, counts, indices) -> None:
    """A malformed mesh is an error naming the prim (no silently wrong image)."""

    def bad(why: str) -> MvptError:
        return MvptError(f"mesh <{path}>: {why}", source=source)

    if (counts < 0).any():
        raise bad("faceVertexCounts has negative counts")
    if int(counts.sum()) != len(indices):
        raise bad(
            f"faceVertexCounts add up to {int(counts.sum())} but faceVertexIndices has "
            f"{len(indices)} entries"
        )
    if len(indices) and (indices.min() < 0 or indices.max() >= len(points)):
        raise bad(
            f"faceVertexIndices refer to point {int(indices.max())} but the mesh has "
            f"{len(points)} points"
        )
    if not np.isfinite(points).all():
        raise bad("points has values that are not finite")


def _per_corner(topo: Topology, values, interp: str, indices, name: str, fallbacks):
    """Key of each face corner into ``values`` for interpolation ``interp``."""
    corners = len(topo.corner_point)
    if interp == "constant":
        keys = np.zeros(corners, dtype=np.int64)
    elif interp == "uniform":
        keys = topo.corner_face
    elif interp in ("vertex", "varying"):
        keys = topo.corner_point
    elif interp == "faceVarying":
        keys = np.arange(corners, dtype=np.int64)
    else:
        fallbacks.add(f"unknown interpolation {interp!r}: primvar ignored", name)
        return None
    if indices is not None:
        if len(keys) and keys.max() >= len(indices):
            fallbacks.add(f"has {len(indices)} indices, needs more ({interp}): ignored", name)
            return None
        keys = indices[keys]
    if len(keys) and (keys.max() >= len(values) or keys.min() < 0):
        fallbacks.add(f"has {len(values)} values, too few for {interp}: ignored", name)
        return None
    return Primvar(values, keys, interp)


def _normals(prim, mesh, time):
    """Authored normals: ``primvars:normals`` over ``normals``, per-corner keys later."""
    from pxr import UsdGeom

    pv = UsdGeom.PrimvarsAPI(prim).GetPrimvar("normals")
    if pv and pv.HasValue():
        values = _array(pv.Get(time), 3)
        indices = _array(pv.GetIndices(time), 0).astype(np.int64) if pv.IsIndexed() else None
        return _Pending(values, pv.GetInterpolation(), indices, str(pv.GetAttr().GetPath()))
    attr = mesh.GetNormalsAttr()
    if attr.HasValue():
        values = _array(attr.Get(time), 3)
        if len(values):
            return _Pending(values, mesh.GetNormalsInterpolation(), None, str(attr.GetPath()))
    return None


@dataclass
class _Pending:
    """Normals read before the corners are known."""

    values: np.ndarray
    interpolation: str
    indices: np.ndarray | None
    name: str


def _row_keys(keys: np.ndarray) -> np.ndarray:
    """One int64 per row of non-negative ints, equal exactly where the rows are
    (mixed radix; rows themselves where the product of ranges would overflow)."""
    key = keys[:, 0].copy()
    total = float(key.max()) + 1.0
    for col in keys.T[1:]:
        radix = int(col.max()) + 1
        total *= radix
        if total >= 2.0**62:
            return np.unique(keys, axis=0, return_inverse=True)[1].ravel()
        key = key * radix + col
    return key


def _smooth_normals(topo: Topology) -> np.ndarray:
    """Per prim point: the sum of the normals of the faces around it, each face's
    area-weighted normal (the sum over its triangles) counted once per corner."""
    if topo.point_normals is None:
        m = topo.world
        p = topo.points[topo.corner_point[topo.triangles]] @ m[:3, :3].T  # (T, 3, 3)
        cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])  # 2 area n, front side
        faces = topo.face_count
        face_n = np.stack(
            [np.bincount(topo.triangle_face, cross[:, k], minlength=faces) for k in range(3)], 1
        )
        corner_n = face_n[topo.corner_face]
        n = len(topo.points)
        acc = np.stack(
            [np.bincount(topo.corner_point, corner_n[:, k], minlength=n) for k in range(3)], 1
        )
        topo.point_normals = unit(acc)
    return topo.point_normals


def _cube(size: float):
    """A Cube gprim (edge ``size``, centred) as 6 quads with uniform normals."""
    h = 0.5 * size
    points = np.array([[x, y, z] for x in (-h, h) for y in (-h, h) for z in (-h, h)])
    # Corners listed counter-clockwise seen from outside (point index = 4x + 2y + z).
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    normals = np.array([[-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0], [0, 0, -1], [0, 0, 1.0]])
    counts = np.full(6, 4, dtype=np.int64)
    return (
        points,
        counts,
        np.array(quads, dtype=np.int64).ravel(),
        _Pending(normals, "uniform", None, ""),
    )


def _sphere(radius: float):
    """A Sphere gprim as a latitude-longitude mesh with normals p / r."""
    rings, segs = SPHERE_RINGS, SPHERE_SEGMENTS
    theta = np.linspace(0.0, math.pi, rings + 1)[1:-1]  # inner rings, from +Y down
    phi = np.linspace(0.0, 2 * math.pi, segs, endpoint=False)
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    unit = np.stack([np.sin(th) * np.sin(ph), np.cos(th), np.sin(th) * np.cos(ph)], -1)
    unit = np.concatenate([[[0, 1, 0]], unit.reshape(-1, 3), [[0, -1, 0]]])
    south = len(unit) - 1

    def ring(i, j):  # point of inner ring i, segment j
        return 1 + i * segs + (j % segs)

    faces: list[list[int]] = []
    for j in range(segs):
        faces.append([0, ring(0, j), ring(0, j + 1)])
        for i in range(rings - 2):
            faces.append([ring(i, j), ring(i + 1, j), ring(i + 1, j + 1), ring(i, j + 1)])
        faces.append([ring(rings - 2, j), south, ring(rings - 2, j + 1)])
    counts = np.array([len(f) for f in faces], dtype=np.int64)
    indices = np.array([i for f in faces for i in f], dtype=np.int64)
    return radius * unit, counts, indices, _Pending(unit, "vertex", None, "")
