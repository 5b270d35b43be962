"""World-space triangle meshes from NumPy arrays, for the importers (glTF, USD).

Vertices are transformed by a local-to-world matrix M (4x4, column vectors,
points as rows: p' = p M^T + t), normals by the inverse transpose, n' = M^-T n
(as rows: n M^-1), then normalised.  Where M mirrors (det M < 0) the winding
is reversed, so that Mitsuba's geometric normal stays on the front side
(glTF spec 3.7.4; USD: also for ``leftHanded`` meshes).  :func:`mitsuba_mesh`
makes the ``mi.Mesh``; every array goes through :func:`mvpt.arrays.jit_array`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    import mitsuba as mi


def transform_points(m: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 3) points moved by the 4x4 matrix ``m``: p' = M p."""
    p = np.asarray(points, dtype=np.float64)
    return p @ m[:3, :3].T + m[:3, 3]


def transform_normals(m: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(N, 3) unit normals under the 4x4 matrix ``m``: n' = M^-T n, normalised."""
    return unit(np.asarray(normals, dtype=np.float64) @ np.linalg.inv(m[:3, :3]))


def front_faces(faces: np.ndarray, m: np.ndarray, left_handed: bool = False) -> np.ndarray:
    """(F, 3) ``faces`` with their winding reversed (corners 0, 2, 1) where exactly
    one of ``left_handed`` and "``m`` mirrors" holds, so that the front side stays
    the counter-clockwise one in world space."""
    if left_handed != bool(np.linalg.det(m[:3, :3]) < 0):
        return faces[:, [0, 2, 1]]
    return faces


def unit(v: np.ndarray) -> np.ndarray:
    """Rows of ``v`` normalised (zero rows stay zero)."""
    length = np.linalg.norm(v, axis=1, keepdims=True)
    return v / np.where(length > 0, length, 1.0)


def mitsuba_mesh(
    mesh_id: str,
    positions: np.ndarray,
    faces: np.ndarray,
    props: mi.Properties,
    normals: np.ndarray | None = None,
    uvs: np.ndarray | None = None,
    colors: np.ndarray | None = None,
    smooth: bool = False,
) -> mi.Mesh:
    """A ``mi.Mesh`` (``props``: its bsdf, emitter) of world-space ``positions``
    (V, 3), ``faces`` (F, 3), and where given ``normals`` (V, 3), ``uvs`` (V, 2)
    and ``colors`` (V, 3, the ``vertex_color`` attribute).  Without normals,
    ``smooth``: Mitsuba computes smooth vertex normals from the positions (and
    again whenever an animation moves them); else the mesh is flat shaded."""
    import mitsuba as mi

    from ..arrays import jit_array

    mesh = mi.Mesh(
        mesh_id,
        len(positions),
        len(faces),
        props,
        has_vertex_normals=normals is not None or smooth,
        has_vertex_texcoords=uvs is not None,
    )
    if colors is not None:
        mesh.add_attribute("vertex_color", 3, jit_array(mi.Float, colors))
    params = mi.traverse(mesh)
    params["vertex_positions"] = jit_array(mi.Float, positions)
    params["faces"] = jit_array(mi.UInt32, faces)
    if normals is not None:
        params["vertex_normals"] = jit_array(mi.Float, normals)
    if uvs is not None:
        params["vertex_texcoords"] = jit_array(mi.Float, uvs)
    params.update()
    return mesh
