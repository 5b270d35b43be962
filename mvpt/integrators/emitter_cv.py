"""The emitter control variate: a fixed beta for bins that lie inside a light.

A pixel's weight sum C (the estimator applied to radiance 1) has E[C_i] = n e_i
in every sub-pixel bin i (mvpt.film).  For any beta that does not depend on
the render's random numbers,

    image = S / n - sum_i beta_i (C_i / n - e_i)

has the mean of S / n: E[C_i / n - e_i] = 0.  The halves' control variate
(mvpt.film.combine_halves) takes beta from the other half film, which needs
two independent halves; a static render does better with one film sequence
over all its passes (Schedule.film_sequence) and then has no independent
half to take beta from.

Inside a light seen directly the radiance is the emitted one, constant or
smooth, and a multi-view pixel's error there is almost all count noise: Le
times how far C fell from n.  So beta_i = Le where rays through the four
corners of bin i (lens centre, time 0) all hit an emitter with the same Le,
and 0 elsewhere.  Those rays are traced once per render and are fixed by the
scene and the cameras alone, so the correction is exactly unbiased whatever
they hit: a bin that only looks inside (a thin occluder between its corners)
just gets a less useful correction.
"""

from __future__ import annotations

import functools
import math

import drjit as dr
import mitsuba as mi
import numpy as np

from ..arrays import jit_array
from ..camera import CameraArray

#: Corners whose Le differs by less than this (relative) count as one light.
SAME_RADIANCE = 1e-4
#: Rays per wavefront: a larger band raises a many-view render's peak memory
#: for the whole render (docs/benchmarks.md, 200 views).
MAX_LANES = 1 << 18


def emitted(scene: mi.Scene, environment: bool = False):
    """A :func:`iter_corner_grids` value: Le of the emitter a ray hits (0 where none).
    ``environment``: a ray that leaves the scene sees the environment emitter
    (else 0 there)."""

    def value(si: mi.SurfaceInteraction3f) -> mi.Color3f:
        emitter = si.emitter(scene)
        on = emitter != None  # noqa: E711 (Dr.Jit pointer comparison)
        if not environment:
            on &= si.is_valid()
        return dr.select(on, emitter.eval(si, on), 0.0)

    return value


def iter_corner_grids(scene: mi.Scene, cameras: CameraArray, value, side: int = 1, views=None):
    """``value(si)`` of the hits of rays through the bin corners (``side`` x
    ``side`` bins a pixel; lens centre, time 0) of every observer of ``views``
    (indices; default all), yielded as (k, (side H + 1, side W + 1, C) array)
    in order.  ``value`` returns a Dr.Jit vector (Color3f, ...) or a tuple of
    Floats, C channels.  One wavefront for many views, in bands of at most
    MAX_LANES rays (a launch per view cost 100-view rigs most of a second);
    only the views a band has not finished are held (200 views at 800 x 800
    would take 2 GB at once)."""
    observers = cameras.observers
    views = list(range(len(observers)) if views is None else views)
    shapes = {k: (observers[k].height * side + 1, observers[k].width * side + 1) for k in views}
    sizes = [shapes[k][0] * shapes[k][1] for k in views]
    starts = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    total = int(starts[-1])
    pending: list[np.ndarray] = []  # the next view's values so far
    view = 0  # the next view to yield
    for b0 in range(0, total, MAX_LANES):
        b1 = min(total, b0 + MAX_LANES)
        ks, gx, gy = [], [], []
        for k, v0, v1 in zip(views, starts[:-1], starts[1:], strict=True):
            lo, hi = max(b0, v0), min(b1, v1)
            if lo >= hi:
                continue
            local = np.arange(lo - v0, hi - v0, dtype=np.int64)
            ks.append(np.full(local.size, k, dtype=np.uint32))
            gy.append((local // shapes[k][1]).astype(np.float32) / side)
            gx.append((local % shapes[k][1]).astype(np.float32) / side)
        observer = jit_array(mi.UInt32, np.concatenate(ks))
        gx, gy = np.concatenate(gx), np.concatenate(gy)
        film = mi.Point2f(jit_array(mi.Float, gx), jit_array(mi.Float, gy))
        ray = cameras.sample_ray(observer, film, mi.Point2f(0.5, 0.5))
        band = value(scene.ray_intersect(ray))
        dr.eval(band)
        if isinstance(band, tuple | list):
            band = np.stack([np.asarray(c, dtype=np.float32) for c in band])
        else:
            band = np.asarray(band, dtype=np.float32)
        band = band.reshape(-1, b1 - b0).T  # (C, n) -> (n, C)
        at = b0
        while view < len(views) and at < b1:
            end = min(b1, int(starts[view + 1]))
            pending.append(band[at - b0 : end - b0])
            at = end
            if end == starts[view + 1]:  # the view is whole
                k = views[view]
                grid = np.concatenate(pending) if len(pending) > 1 else pending[0].copy()
                pending = []
                view += 1
                yield k, grid.reshape(*shapes[k], -1)


def pixel_corners(le: np.ndarray) -> list[np.ndarray]:
    """The four corners' values of every bin, from values at the (ny + 1, nx + 1)
    corner grid: [top left, top right, bottom left, bottom right], each (ny, nx, ...)."""
    return [le[:-1, :-1], le[:-1, 1:], le[1:, :-1], le[1:, 1:]]


def largest(arrays: list[np.ndarray]) -> np.ndarray:
    """Elementwise maximum of equally shaped arrays (such as :func:`pixel_corners`).
    Pairwise ``np.maximum``, not ``np.max`` of their stack: NumPy's reductions
    over a leading or middle axis are many times slower (docs/benchmarks.md)."""
    return functools.reduce(np.maximum, arrays)


def smallest(arrays: list[np.ndarray]) -> np.ndarray:
    """Elementwise minimum of equally shaped arrays (see :func:`largest`)."""
    return functools.reduce(np.minimum, arrays)


def emitter_bins(
    scene: mi.Scene, cameras: CameraArray, bins: int
) -> tuple[np.ndarray, np.ndarray] | None:
    """(rows, beta): the global pixels with a bin inside a light, and beta
    (len(rows), bins, 3) for them (0 for the bins that are not); None where no
    bin of a box-filter observer is inside one."""
    side = math.isqrt(bins)
    rows, betas = [], []
    box = [k for k, o in enumerate(cameras.observers) if o.pixel_filter == "box"]
    for k, grid in iter_corner_grids(scene, cameras, emitted(scene), side, box):
        obs, offset = cameras.observers[k], cameras.pixel_offsets_host[k]
        corners = pixel_corners(grid)
        lum = corners[0].sum(-1)
        inside = lum > 0
        for c in corners[1:]:
            inside &= np.abs(c - corners[0]).max(-1) <= SAME_RADIANCE * lum
        if not inside.any():
            continue
        beta = np.where(inside[..., None], 0.25 * sum(corners), 0.0).astype(np.float32)
        # (y, by, x, bx, 3) -> (pixel, bin = side * by + bx, 3), as Film.sub_bin numbers them.
        beta = beta.reshape(obs.height, side, obs.width, side, 3).transpose(0, 2, 1, 3, 4)
        beta = beta.reshape(obs.pixel_count, bins, 3)
        local = np.flatnonzero(inside.reshape(obs.height, side, obs.width, side).any(axis=(1, 3)))
        rows.append(int(offset) + local)
        betas.append(beta[local])
    if not rows:
        return None
    return np.concatenate(rows), np.concatenate(betas)
