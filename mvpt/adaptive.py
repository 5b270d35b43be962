"""Adaptive sampling over every pixel of every observer (paper section 4.3).

Passes
    Passes 0 and 1 (the pilot) give every pixel of every observer the same
    number of native samples.  Every later pass draws its native samples from a
    *sample map*: ``n(p)`` samples for global pixel p (all observers' pixels
    concatenated), proportional to the estimated relative error of p, with at
    least one sample per pixel so that every pass on its own is an unbiased
    estimate of every pixel.

Error estimate
    Even and odd passes are accumulated into two half films A and B.  Both are
    unbiased estimates of the image, so ``|A - B| / 2`` estimates the standard
    deviation of their mean per pixel, shared contributions included (a pixel
    that many views' paths already reach needs fewer native samples).  The map
    uses the relative error ``|A - B| / 2 / (I + 0.01)`` (luminance), smoothed
    over 3 x 3 pixels to damp its own noise.  This is the half-buffer estimate
    estimate of the error; it needs no reference and is cheap.

Unbiasedness
    A pass is unbiased whatever its map (the map is fixed before the pass),
    provided every estimator divides by the densities it sampled with: native
    density ``D_j(p) = n_j(p) / n_ref`` enters the multi-view weights exactly
    (mvpt.sharing.weights).  Passes are averaged with weights n_ref fixed
    before each pass, so the result stays unbiased.  Tent and gaussian views:
    interior film points are uniform on each pixel's square, so the density at
    x is n(p(x)) cover(x) / n_ref where the pixels of each group of the
    filter's edge band (CameraArray.edge_groups: the edge pixels' film points,
    drawn from the filter, land in their own group) share one count; the map
    gives each group the largest count among its pixels.
"""

from __future__ import annotations

import time

import numpy as np

from .camera import CameraArray, level_edge_groups

#: Pilot passes before the map adapts (one per half film).
PILOT_PASSES = 2
#: No pixel gets more than this multiple of the mean samples per pass.
MAX_RATIO = 16.0
#: Added to the pixel value in the relative error (avoids dividing by 0).
RELATIVE_EPS = 0.01
#: A deliberately broken map, for the test that must fail on it: a wide
#: filter's edge groups left with counts of their own.
BROKEN_BAND = False


def luminance(rgb: np.ndarray) -> np.ndarray:
    return rgb @ np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)


class SampleMap:
    """Native samples per global pixel for one pass, and the totals so far."""

    def __init__(self, cameras: CameraArray):
        self.cameras = cameras
        self.total = np.zeros(cameras.pixel_total, dtype=np.float64)
        self.counts: np.ndarray | None = None
        #: Per global pixel, its group of the wider filters' edge bands (one count each).
        self.groups = cameras.edge_groups()

    def set_uniform(self, spp: int) -> None:
        self.counts = np.full(self.cameras.pixel_total, spp, dtype=np.uint32)

    def set_from_error(self, rel_error: np.ndarray, mean_spp: float) -> None:
        """n(p) proportional to the relative error, >= 1, mean about ``mean_spp``."""
        e = np.nan_to_num(np.asarray(rel_error, dtype=np.float64), nan=0.0, posinf=0.0)
        e = np.maximum(e, 0.0)
        budget = mean_spp * e.size
        extra = budget - e.size  # one sample per pixel is always given
        if extra <= 0 or e.sum() <= 0:
            self.set_uniform(max(1, round(mean_spp)))
            return
        share = np.minimum(e / e.sum() * extra, MAX_RATIO * mean_spp)
        # Stochastic rounding keeps the expected budget without a bias in the map.
        rng = np.random.default_rng(int(e.size + extra))
        self.set_counts(1 + np.floor(share + rng.random(e.size)))

    def set_counts(self, n: np.ndarray) -> None:
        """``n`` samples per global pixel, each group of a wide filter's edge
        band on its largest count (module docstring)."""
        n = np.asarray(n, dtype=np.float64).copy()
        if not BROKEN_BAND:
            level_edge_groups(n, self.groups)
        self.counts = n.astype(np.uint32)

    def record(self) -> None:
        self.total += self.counts

    @property
    def lanes(self) -> int:
        return int(self.counts.sum(dtype=np.int64))

    def per_observer(self, values: np.ndarray) -> dict[str, np.ndarray]:
        """Split a per-global-pixel array into (H, W) arrays per observer name."""
        out = {}
        for obs, off in zip(self.cameras.observers, self.cameras.pixel_offsets_host, strict=True):
            n = obs.width * obs.height
            out[obs.name] = values[int(off) : int(off) + n].reshape(obs.height, obs.width)
        return out


def _box3(img: np.ndarray) -> np.ndarray:
    """3 x 3 box blur of an (H, W) array, edges replicated."""
    p = np.pad(img, 1, mode="edge")
    h, w = img.shape
    return sum(p[i : i + h, j : j + w] for i in range(3) for j in range(3)) / 9.0


def half_error(
    half_a: dict, half_b: dict, cameras: CameraArray, relative: bool = True, smooth: bool = True
) -> np.ndarray:
    """Per global pixel, the half films' error estimate ``|A - B| / 2`` (luminance):
    over ``|mean| + RELATIVE_EPS`` where ``relative``, smoothed over 3 x 3 pixels
    where ``smooth`` (the sample map's); unsmoothed, its square estimates the
    variance of the halves' mean (equal halves; mvpt.integrators.choice)."""
    parts = []
    for obs in cameras.observers:
        a, b = luminance(half_a[obs.name]), luminance(half_b[obs.name])
        err = 0.5 * np.abs(a - b)
        if relative:
            err = err / (np.abs(0.5 * (a + b)) + RELATIVE_EPS)
        parts.append((_box3(err) if smooth else err).ravel())
    return np.concatenate(parts)


def relative_error(half_a: dict, half_b: dict, cameras: CameraArray) -> np.ndarray:
    """Smoothed per-pixel relative error estimate, one value per global pixel."""
    return half_error(half_a, half_b, cameras)


class AdaptiveSampler:
    """The adaptive sampler of one render: the sample map of each pass after
    the pilots, each pixel's next film-sequence index per half film, the
    error estimates; ``seconds``: its own wall time (estimates, maps)."""

    def __init__(self, sample_map: SampleMap):
        self.map = sample_map
        self.cameras = sample_map.cameras
        pixels = self.cameras.pixel_total
        #: The next film-sequence index of each pixel, per half film.
        self.pixel_counters = [np.zeros(pixels, dtype=np.uint32) for _ in range(2)]
        self.errors: list[float] = []
        self.seconds = 0.0

    def relative_error(self, halves) -> np.ndarray:
        a, b = halves
        return relative_error(a.images(), b.images(), self.cameras)

    def measure(self, halves) -> float:
        """The mean relative error estimate of the two half films (kept per pass)."""
        t0 = time.perf_counter()
        error = float(np.mean(self.relative_error(halves)))
        self.errors.append(error)
        self.seconds += time.perf_counter() - t0
        return error

    def set_map(self, halves, mean_spp: int) -> None:
        """The sample map of the next pass, from the halves' error estimate."""
        t0 = time.perf_counter()
        self.map.set_from_error(self.relative_error(halves), mean_spp)
        self.seconds += time.perf_counter() - t0

    def advance(self, half: int) -> None:
        """After a pass into half film ``half``: its pixels' sequences go on."""
        self.pixel_counters[half] += self.map.counts.astype(np.uint32)

    def stats(self) -> dict:
        return {
            "errors_per_pass": self.errors,
            "pilot_passes": PILOT_PASSES,
            "sampler_seconds": self.seconds,
        }

    def maps(self, halves, per_view_spp: dict) -> dict:
        """The per-observer maps written next to the images (samples, error)."""
        error = self.relative_error(halves).astype(np.float32)
        return {"samples": per_view_spp, "error": self.map.per_observer(error)}
