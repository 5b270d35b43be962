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

import math

import drjit as dr
import mitsuba as mi
import numpy as np

from ..arrays import jit_array
from ..camera import CameraArray

#: Corners whose Le differs by less than this (relative) count as one light.
SAME_RADIANCE = 1e-4
#: Rays per wavefront (bounds memory on very large films).
MAX_LANES = 1 << 20


def corner_radiance(
    scene: mi.Scene,
    cameras: CameraArray,
    k: int,
    nx: int,
    ny: int,
    side: int,
    environment: bool = False,
) -> np.ndarray:
    """Le (ny + 1, nx + 1, 3) seen through the bin corners of observer k (0 where
    the ray hits no emitter), traced in bands of at most MAX_LANES rays.
    ``environment``: a ray that leaves the scene sees the environment emitter
    (else 0 there)."""

    def emitted(si: mi.SurfaceInteraction3f) -> mi.Color3f:
        emitter = si.emitter(scene)
        on = emitter != None  # noqa: E711 (Dr.Jit pointer comparison)
        if not environment:
            on &= si.is_valid()
        return dr.select(on, emitter.eval(si, on), 0.0)

    return corner_values(scene, cameras, k, nx, ny, side, emitted)


def corner_values(
    scene: mi.Scene, cameras: CameraArray, k: int, nx: int, ny: int, side: int, value
) -> np.ndarray:
    """``value(si)`` (a Color3f) of the hits of rays through the bin corners of
    observer k (lens centre, time 0), (ny + 1, nx + 1, 3), traced in bands of
    at most MAX_LANES rays."""
    out = np.zeros((ny + 1, nx + 1, 3), np.float32)
    rows = max(1, MAX_LANES // (nx + 1))
    for y0 in range(0, ny + 1, rows):
        y1 = min(ny + 1, y0 + rows)
        gy, gx = np.meshgrid(
            np.arange(y0, y1, dtype=np.float32) / side,
            np.arange(nx + 1, dtype=np.float32) / side,
            indexing="ij",
        )
        film = mi.Point2f(jit_array(mi.Float, gx), jit_array(mi.Float, gy))
        observer = dr.opaque(mi.UInt32, k, gx.size)  # not a literal: one kernel for all views
        ray = cameras.sample_ray(observer, film, mi.Point2f(0.5, 0.5))
        band = np.array(value(scene.ray_intersect(ray)), dtype=np.float32).T  # (3, n) -> (n, 3)
        out[y0:y1] = band.reshape(y1 - y0, nx + 1, 3)
    return out


def pixel_corners(le: np.ndarray) -> list[np.ndarray]:
    """The four corners' values of every bin, from values at the (ny + 1, nx + 1)
    corner grid: [top left, top right, bottom left, bottom right], each (ny, nx, ...)."""
    return [le[:-1, :-1], le[:-1, 1:], le[1:, :-1], le[1:, 1:]]


def emitter_bins(
    scene: mi.Scene, cameras: CameraArray, bins: int
) -> tuple[np.ndarray, np.ndarray] | None:
    """(rows, beta): the global pixels with a bin inside a light, and beta
    (len(rows), bins, 3) for them (0 for the bins that are not); None where no
    bin of a box-filter observer is inside one."""
    side = math.isqrt(bins)
    rows, betas = [], []
    for k, (obs, offset) in enumerate(
        zip(cameras.observers, cameras.pixel_offsets_host, strict=True)
    ):
        if obs.pixel_filter != "box":
            continue
        nx, ny = obs.width * side, obs.height * side
        le = corner_radiance(scene, cameras, k, nx, ny, side)
        corners = pixel_corners(le)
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
