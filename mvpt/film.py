"""One accumulation buffer for every pixel of every observer.

The films of all observers are concatenated into one flat RGB buffer (pixel
``p`` of observer ``k`` at ``offset_k + p``) so that a wavefront mixing
observers splats with one scatter.  Contributions are *density-normalised*:
each splatted value is ``f / D`` with ``D`` the sample density per pixel area,
expressed in units of one sample per pixel per pass.  The image is the sum
divided by the number of passes' worth of samples recorded with
:meth:`Film.add_samples` (for the independent method: the spp), never by a
sum of weights (a ratio estimator would be biased at edges; method.md).

Pixel filters: box (each film point belongs to exactly one pixel) and tent
(radius one pixel): a contribution at film point x adds tent(x - c_q) * value
to each of the (up to) four pixels q around it.  Native film points of a tent
observer are drawn as c_p + tent offset, so their density at x is
n * cover(x) with cover(x) = sum_p tent(x - c_p) = cx(x) cy(y),
cx = clip(min(x + 1/2, W + 1/2 - x), 0, 1) (1 away from the border); every
estimator divides by it (:meth:`Film.coverage`).  This keeps the tent-filtered
pixel integrals unbiased up to the image border.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

from .camera import CameraArray

#: Largest film copy set (bytes, all threads together) for expanded splats
#: (64 views at 512x512 on 2 threads would take 400 MB more: atomics there).
EXPAND_BUDGET_BYTES = 256 << 20


def _reduce_mode(floats: int) -> dr.ReduceMode:
    """How splats add into the film.  On the LLVM backend, atomic additions are
    about 3x slower than ``Expand`` (one private film copy per thread, added up
    once per kernel; measured on 4M splats into a 25-view 128x128 film) as long
    as the copies are small enough to keep."""
    if dr.backend_v(mi.Float) == dr.JitBackend.LLVM:
        threads = max(1, dr.thread_count())
        if 4 * floats * threads <= EXPAND_BUDGET_BYTES:
            return dr.ReduceMode.Expand
    return dr.ReduceMode.Auto


class Film:
    def __init__(self, cameras: CameraArray):
        self.cameras = cameras
        self.pixel_total = cameras.pixel_total
        self.data = dr.zeros(mi.Float, 3 * self.pixel_total)
        self.nonfinite = dr.zeros(mi.UInt32, 1)
        self.reduce_mode = _reduce_mode(3 * self.pixel_total)
        #: Samples per pixel recorded so far (the divisor of the image).
        self.spp = 0.0

    def pixel_index(self, k: mi.UInt32, film: mi.Point2f) -> tuple[mi.UInt32, mi.Bool]:
        """Global pixel index of film position ``film`` of observer k (box filter)."""
        cams = self.cameras
        w = dr.gather(mi.UInt32, cams.width, k)
        h = dr.gather(mi.UInt32, cams.height, k)
        x = mi.UInt32(dr.clip(mi.Int32(dr.floor(film.x)), 0, mi.Int32(w) - 1))
        y = mi.UInt32(dr.clip(mi.Int32(dr.floor(film.y)), 0, mi.Int32(h) - 1))
        inside = (film.x >= 0) & (film.y >= 0) & (film.x < mi.Float(w)) & (film.y < mi.Float(h))
        return dr.gather(mi.UInt32, cams.pixel_offset, k) + y * w + x, inside

    def coverage(self, k: mi.UInt32, film: mi.Point2f) -> mi.Float | float:
        """Native film-sample density at ``film`` per sample per pixel: 1 (box) or cover(x)."""
        cams = self.cameras
        if not cams.any_tent:
            return 1.0
        w = mi.Float(dr.gather(mi.UInt32, cams.width, k))
        h = mi.Float(dr.gather(mi.UInt32, cams.height, k))
        cx = dr.clip(dr.minimum(film.x + 0.5, w + 0.5 - film.x), 0.0, 1.0)
        cy = dr.clip(dr.minimum(film.y + 0.5, h + 0.5 - film.y), 0.0, 1.0)
        return dr.select(dr.gather(mi.Bool, cams.tent, k), cx * cy, 1.0)

    def _add(self, index: mi.UInt32, value: mi.Spectrum, active: mi.Bool) -> None:
        base = index * 3
        mode = self.reduce_mode
        dr.scatter_add(self.data, value.x, base, active, mode=mode)
        dr.scatter_add(self.data, value.y, base + 1, active, mode=mode)
        dr.scatter_add(self.data, value.z, base + 2, active, mode=mode)

    def splat(self, k: mi.UInt32, film: mi.Point2f, value: mi.Spectrum, active=True) -> None:
        """Add ``value`` (already divided by its sample density) at ``film`` of observer k.

        Non-finite values never reach the film: they are counted and dropped.
        """
        active = mi.Bool(active)
        finite = dr.isfinite(value.x) & dr.isfinite(value.y) & dr.isfinite(value.z)
        dr.scatter_add(self.nonfinite, mi.UInt32(1), mi.UInt32(0), active & ~finite)
        active &= finite
        cams = self.cameras
        tent = dr.gather(mi.Bool, cams.tent, k) if cams.any_tent else mi.Bool(False)
        index, inside = self.pixel_index(k, film)
        self._add(index, value, active & inside & ~tent)
        if not cams.any_tent:
            return
        # Tent: the four pixels whose centres are within one pixel of x.
        w = dr.gather(mi.UInt32, cams.width, k)
        h = dr.gather(mi.UInt32, cams.height, k)
        offset = dr.gather(mi.UInt32, cams.pixel_offset, k)
        x0 = mi.Int32(dr.floor(film.x - 0.5))
        y0 = mi.Int32(dr.floor(film.y - 0.5))
        for dx in (0, 1):
            for dy in (0, 1):
                qx, qy = x0 + dx, y0 + dy
                wx = dr.maximum(1.0 - dr.abs(film.x - (mi.Float(qx) + 0.5)), 0.0)
                wy = dr.maximum(1.0 - dr.abs(film.y - (mi.Float(qy) + 0.5)), 0.0)
                ok = active & tent & (qx >= 0) & (qy >= 0) & (qx < mi.Int32(w)) & (qy < mi.Int32(h))
                q = offset + mi.UInt32(dr.maximum(qy, 0)) * w + mi.UInt32(dr.maximum(qx, 0))
                self._add(q, value * (wx * wy), ok)

    def add_samples(self, spp: float) -> None:
        self.spp += spp

    def merged_with(self, other: Film) -> Film:
        """One film holding the sums and sample counts of both."""
        out = Film(self.cameras)
        out.data = self.data + other.data
        out.nonfinite = self.nonfinite + other.nonfinite
        out.spp = self.spp + other.spp
        return out

    def nonfinite_count(self) -> int:
        return int(self.nonfinite[0])

    def images(self) -> dict[str, np.ndarray]:
        """Per observer: linear RGB, float32, shape (height, width, 3)."""
        data = np.array(self.data, dtype=np.float32).reshape(-1, 3)
        if self.spp > 0:
            data = data / np.float32(self.spp)
        out = {}
        for obs, off in zip(self.cameras.observers, self.cameras.pixel_offsets_host, strict=True):
            n = obs.width * obs.height
            out[obs.name] = data[int(off) : int(off) + n].reshape(obs.height, obs.width, 3)
        return out
