"""Which observers can see a shared vertex at all: a table by position and normal.

A prefix (native observer l, hit y, oriented geometric normal n' = the
normal on l's side of the surface, lens sample u) is a candidate for observer
k only if k passes the cheap tests of :func:`mvpt.sharing.shift.shift_to`:

    y in front of k's near plane, y's film point on k's film for u, and
    n' . (L_k - y) > 0 (k's lens point L_k on the side l sees).

Each is a function of (y, n', u) and k alone.  :class:`ViewCull` keeps, for
every *bin* (a cell of a grid over the scene's bounding box x a cube-map bin
of directions n'), the sorted list of observers that pass all three for
*some* y in the cell, n' in the bin and lens point on k's aperture: a
superset of the candidates of every prefix in the bin.  The staged layout
(:mod:`mvpt.sharing.pairs`) builds pair lanes only for the observers of a
prefix's bin (and l), runs the exact cheap tests on those, and drops only
pairs that fail them: a dropped pair has V_k = 0, p_sel = 0 and no
contribution, so no weight, sum or sample changes (docs/derivations.md,
"Culling").

Necessary conditions, for a cell of centre c and radius rho (its bounding
sphere), k's camera frame (X left, Y up, Z forward from k's origin), its
film window [a_lo, a_hi] x [b_lo, b_hi] on the plane Z = 1 (from
:meth:`CameraArray.sample_ray` through the film's corners, so that any
projection the camera module implements is followed), lens radius R and
focus distance F.  Through lens point (l_x, l_y), y projects to
a = l_x / F + (X - l_x) / Z, so over the aperture a ranges over
X / Z +- R |1 / F - 1 / Z|, and y can land inside only if

    min_S (X - a_hi Z) = (c_X - a_hi c_Z) - rho sqrt(1 + a_hi^2) <= R (|c_Z / F - 1| + rho / F)
    min_S (a_lo Z - X) = (a_lo c_Z - c_X) - rho sqrt(1 + a_lo^2) <= R (|c_Z / F - 1| + rho / F)

(likewise for b and Y) and c_Z + rho > near.  The side test: the
directions from the cell to k's aperture lie in a cone about v = o_k - c of
half-angle beta = asin((rho + R) / |v|), n' in the bin's cone (axis m,
half-angle theta), so some pair has n' . (L_k - y) > 0 only if

    angle(m, v) < pi / 2 + theta + beta, i.e. m . v / |v| > -sin(theta + beta).

Every bound carries a small margin for float32 rounding in the kernels.  The
grid spans the hits of a few camera rays per view (a scene's bounding box is
often mostly floor or sky no view frames), and a y outside it takes the last
bin, which lists every observer: the grid's extent decides how much the
table culls, never what it keeps.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

from ..arrays import jit_array
from ..camera import CameraArray

#: Cube-map bins of the normal per face side (6 N^2 bins; N = 4: cones of about 20 degrees).
NORMAL_SIDE = 4
#: At most this many list entries in all (bins x observers): the grid is coarser for more views.
MAX_ENTRIES = 1 << 24
#: At most this many cells.
MAX_CELLS = 4096
#: The grid spans the hits of camera rays through SAMPLE_SIDE x SAMPLE_SIDE film
#: points of every view (grown by GRID_MARGIN of its size), not the whole scene.
SAMPLE_SIDE = 17
GRID_MARGIN = 0.05
#: Relative margins for float32 rounding in the kernels (angles in radians).
ANGLE_MARGIN = 1e-3
WINDOW_MARGIN = 1e-4


def normal_bin(n: mi.Vector3f, side: int = NORMAL_SIDE) -> mi.UInt32:
    """Cube-map bin of a direction: face (major axis and sign) x side x side squares."""
    ax, ay, az = dr.abs(n.x), dr.abs(n.y), dr.abs(n.z)
    is_x = (ax >= ay) & (ax >= az)
    is_y = ~is_x & (ay >= az)
    major = dr.select(is_x, n.x, dr.select(is_y, n.y, n.z))
    u = dr.select(is_x, n.y, dr.select(is_y, n.z, n.x))
    v = dr.select(is_x, n.z, dr.select(is_y, n.x, n.y))
    axis = dr.select(is_x, 0, dr.select(is_y, 1, 2))
    face = mi.UInt32(axis * 2) + dr.select(major < 0, 1, 0)
    inv = dr.rcp(dr.abs(major))

    def square(t):
        i = mi.Int32(dr.floor((t * inv + 1.0) * (0.5 * side)))
        return mi.UInt32(dr.clip(i, 0, side - 1))

    return (face * side + square(u)) * side + square(v)


def _normal_cones(side: int) -> tuple[np.ndarray, np.ndarray]:
    """(axes (B, 3), half-angles (B,)) of the bins of :func:`normal_bin`, same order."""
    axes, angles = [], []
    # (u, v) axes per major axis, as normal_bin reads them.
    others = {0: (1, 2), 1: (2, 0), 2: (0, 1)}
    edges = np.linspace(-1.0, 1.0, side + 1)
    for face in range(6):
        a, sign = face // 2, (-1.0 if face % 2 else 1.0)
        bu, bv = others[a]
        for iu in range(side):
            for iv in range(side):
                corners = []
                for u in edges[iu : iu + 2]:
                    for v in edges[iv : iv + 2]:
                        d = np.zeros(3)
                        d[a], d[bu], d[bv] = sign, u, v
                        corners.append(d / np.linalg.norm(d))
                corners = np.array(corners)
                m = corners.sum(axis=0)
                m /= np.linalg.norm(m)
                theta = np.arccos(np.clip(corners @ m, -1.0, 1.0)).max()
                axes.append(m)
                angles.append(theta + ANGLE_MARGIN)
    return np.array(axes), np.array(angles)


def film_windows(cameras: CameraArray, frames=None) -> np.ndarray:
    """(K, 4): a_lo, a_hi, b_lo, b_hi, the film of each observer (its margin for
    a wide pixel filter included) on the plane Z = 1 of its camera frame, from the
    camera rays through the film's corners at the lens centre."""
    obs = cameras.observers
    K = len(obs)
    margin = np.array([o.film_margin for o in obs])
    w = np.array([o.width for o in obs], dtype=np.float64)
    h = np.array([o.height for o in obs], dtype=np.float64)
    k = np.repeat(np.arange(K, dtype=np.uint32), 2)
    fx = np.stack([-margin, w + margin], axis=1).ravel()
    fy = np.stack([-margin, h + margin], axis=1).ravel()
    ray = cameras.sample_ray(mi.UInt32(k), mi.Point2f(fx, fy), mi.Point2f(0.5, 0.5))
    d = np.array(ray.d, dtype=np.float64).T.reshape(K, 2, 3)
    left, up, fwd = frames if frames is not None else _frames(obs)
    z = np.einsum("kcj,kj->kc", d, fwd)
    a = np.einsum("kcj,kj->kc", d, left) / z
    b = np.einsum("kcj,kj->kc", d, up) / z
    pad_a = WINDOW_MARGIN * np.maximum(np.abs(a).max(axis=1), 1e-3)
    pad_b = WINDOW_MARGIN * np.maximum(np.abs(b).max(axis=1), 1e-3)
    a_lo, a_hi = a.min(axis=1) - pad_a, a.max(axis=1) + pad_a
    b_lo, b_hi = b.min(axis=1) - pad_b, b.max(axis=1) + pad_b
    return np.stack([a_lo, a_hi, b_lo, b_hi], axis=1)


def _frames(observers) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(left, up, forward) of every observer, (K, 3) each, as CameraArray packs them."""
    frames = [o.basis() for o in observers]
    left = np.array([-r for r, _, _ in frames])
    up = np.array([u for _, u, _ in frames])
    fwd = np.array([f for _, _, f in frames])
    return left, up, fwd


def grid_shape(extent: np.ndarray, cells: int) -> np.ndarray:
    """Cells per axis, about cubic, at most ``cells`` in all."""
    extent = np.maximum(extent, 1e-3 * max(float(extent.max()), 1e-6))
    side = (float(np.prod(extent)) / cells) ** (1.0 / 3.0)
    while True:
        dims = np.maximum(1, np.ceil(extent / side - 1e-9)).astype(np.int64)
        if int(np.prod(dims)) <= cells:
            return dims
        side *= 1.05


def visible_table(cameras: CameraArray, centres: np.ndarray, rho: float, side: int) -> np.ndarray:
    """(cells x normal bins, K) bools: may observer k pass the cheap tests for some
    y within ``rho`` of a cell centre, n' in the normal bin and lens point (the
    conditions of the module's docstring)."""
    obs = cameras.observers
    K = len(obs)
    axes, theta = _normal_cones(side)
    left, up, fwd = _frames(obs)
    origin = np.array([o.origin for o in obs], dtype=np.float64)
    near = np.array([o.near_clip for o in obs])
    radius = np.array([o.aperture_radius for o in obs])
    focus = np.array([o.focus_distance if o.is_thin_lens else 1.0 for o in obs])
    win = film_windows(cameras, (left, up, fwd))
    rel = centres[:, None, :] - origin[None, :, :]  # (C, K, 3)
    cX = np.einsum("ckj,kj->ck", rel, left)
    cY = np.einsum("ckj,kj->ck", rel, up)
    cZ = np.einsum("ckj,kj->ck", rel, fwd)
    lens = radius * (np.abs(cZ / focus - 1.0) + rho / focus)  # (C, K)

    def within(c_t, lo_t, hi_t):
        upper = (c_t - hi_t * cZ) - rho * np.sqrt(1 + hi_t * hi_t) <= lens
        lower = (lo_t * cZ - c_t) - rho * np.sqrt(1 + lo_t * lo_t) <= lens
        return upper & lower

    frustum = (cZ + rho > near) & within(cX, win[:, 0], win[:, 1])
    frustum &= within(cY, win[:, 2], win[:, 3])
    # Side test: the cone of directions from the cell to k's aperture (half-angle
    # beta about v), against each bin's cone (theta about its axis m):
    # m . v_hat > -sin(theta + beta) = -(sin theta cos beta + cos theta sin beta).
    v = -rel
    dist = np.linalg.norm(v, axis=-1)
    sin_b = np.clip((rho + radius) / np.maximum(dist, 1e-30), 0.0, 1.0).astype(np.float32)
    cos_b = np.sqrt(1.0 - sin_b * sin_b)
    v_hat = (v / np.maximum(dist, 1e-30)[..., None]).astype(np.float32)
    facing = (v_hat.reshape(-1, 3) @ axes.T.astype(np.float32)).reshape(*dist.shape, -1)
    sin_t = np.sin(theta).astype(np.float32)
    cos_t = np.cos(theta).astype(np.float32)
    facing += sin_t * cos_b[..., None]
    facing += cos_t * sin_b[..., None]
    # (theta + beta >= pi / 2, a camera within the cell's sphere included: any
    # direction of n' has a pair on its side.)
    facing = (facing > 0) | (sin_b[..., None] >= cos_t)
    keep = frustum[..., None] & facing  # (C, K, NB)
    return np.ascontiguousarray(keep.transpose(0, 2, 1)).reshape(-1, K)


def sampled_hits_box(scene: mi.Scene, cameras: CameraArray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi): the bounding box of the hits of camera rays through a
    SAMPLE_SIDE x SAMPLE_SIDE grid of film points of every view (lens centre,
    time 0), grown by GRID_MARGIN; the scene's box where no ray hits."""
    obs = cameras.observers
    t = (np.arange(SAMPLE_SIDE, dtype=np.float64) + 0.5) / SAMPLE_SIDE
    gx, gy = np.meshgrid(t, t, indexing="ij")
    w = np.array([o.width for o in obs], dtype=np.float64)[:, None]
    h = np.array([o.height for o in obs], dtype=np.float64)[:, None]
    k = np.repeat(np.arange(len(obs), dtype=np.uint32), gx.size)
    fx, fy = (gx.ravel()[None, :] * w).ravel(), (gy.ravel()[None, :] * h).ravel()
    ray = cameras.sample_ray(mi.UInt32(k), mi.Point2f(fx, fy), mi.Point2f(0.5, 0.5))
    si = scene.ray_intersect(ray)
    valid = np.array(si.is_valid(), dtype=bool)
    p = np.array(si.p, dtype=np.float64).T[valid]
    box = scene.bbox()
    lo, hi = np.array(box.min, dtype=np.float64), np.array(box.max, dtype=np.float64)
    if len(p):
        pad = GRID_MARGIN * (p.max(axis=0) - p.min(axis=0)) + 1e-6
        lo = np.maximum(lo, p.min(axis=0) - pad)
        hi = np.minimum(hi, p.max(axis=0) + pad)
    return lo, hi


class ViewCull:
    """The observers each bin (grid cell x normal bin) may see, as sorted lists.

    ``start[b]``, ``count[b]``: bin b's list in ``entries`` (observer indices,
    ascending); the last bin lists every observer (points outside the grid).
    """

    @staticmethod
    def for_scene(cameras: CameraArray, scene: mi.Scene) -> ViewCull:
        """The table over the part of ``scene`` the views see (sampled_hits_box)."""
        return ViewCull(cameras, *sampled_hits_box(scene, cameras))

    def __init__(self, cameras: CameraArray, lo: np.ndarray, hi: np.ndarray):
        """The table over a grid spanning the box [lo, hi]."""
        K = cameras.count
        self.side = NORMAL_SIDE
        NB = 6 * self.side * self.side
        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        pad = 1e-4 * max(float(np.abs(hi - lo).max()), 1e-3) + 1e-5 * float(np.abs(lo).max())
        lo, hi = lo - pad, hi + pad
        cells = max(1, min(MAX_CELLS, MAX_ENTRIES // (NB * K)))
        dims = grid_shape(hi - lo, cells)
        size = (hi - lo) / dims
        ix, iy, iz = np.meshgrid(*(np.arange(n) for n in dims), indexing="ij")
        centres = lo + (np.stack([ix, iy, iz], axis=-1).reshape(-1, 3) + 0.5) * size
        # The cell's bounding sphere, grown for float32 rounding of y.
        scale = float(np.abs(np.concatenate([lo, hi])).max())
        rho = 0.5 * float(np.linalg.norm(size)) * (1 + 1e-4) + 1e-5 * scale
        keep = visible_table(cameras, centres, rho, self.side)
        counts = keep.sum(axis=1)
        _, ks = np.nonzero(keep)  # row-major: each bin's observers ascending
        entries = np.concatenate([ks, np.arange(K)]).astype(np.uint32)
        counts = np.concatenate([counts, [K]]).astype(np.uint32)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.uint32)
        self.bins = len(counts)
        self.entries_host, self.count_host = entries, counts
        self.start = jit_array(mi.UInt32, starts)
        self.count = jit_array(mi.UInt32, counts)
        self.entries = jit_array(mi.UInt32, entries)
        self._lo = mi.Vector3f(*[float(x) for x in lo])
        self._inv = mi.Vector3f(*[float(1.0 / s) for s in size])
        self._dims = [int(n) for n in dims]
        self._box = [[float(x) for x in lo], [float(x) for x in hi]]

    def bin_of(self, p: mi.Point3f, n_side: mi.Vector3f) -> mi.UInt32:
        """The bin of hits at ``p`` whose normal on the native observer's side is ``n_side``."""
        t = (p - self._lo) * self._inv
        idx = [mi.Int32(dr.floor(c)) for c in (t.x, t.y, t.z)]
        nx, ny, nz = self._dims
        ok = mi.Bool(True)
        for i, n in zip(idx, self._dims, strict=True):
            ok &= (i >= 0) & (i < n)
        cell = (mi.UInt32(idx[0]) * ny + mi.UInt32(idx[1])) * nz + mi.UInt32(idx[2])
        b = cell * (6 * self.side * self.side) + normal_bin(n_side, self.side)
        return dr.select(ok, b, self.bins - 1)

    def stats(self) -> dict:
        """The table's size (stats.json); how much it culls is the renders'
        ``culled_shifts`` against ``candidate_shifts``."""
        return {
            "box": self._box,
            "grid": self._dims,
            "normal_bins": 6 * self.side * self.side,
            "entries": int(len(self.entries_host)),
        }
