"""Native samples: the wavefront of (observer, pixel, sample) lanes.

Lane ``i`` of the global index space ``[0, total_pixels * spp)`` belongs to the
global pixel ``i // spp`` (observers' pixels concatenated, see
:class:`~mvpt.camera.CameraArray`) and is its sample ``i % spp``; Mitsuba's
samplers stratify over the ``spp`` consecutive lanes of a pixel, exactly as in
Mitsuba's own ``render``.  A pass is split into chunks of whole pixels to
bound memory; each chunk reseeds the sampler.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi

from ..backend import mitsuba_warnings_off
from ..camera import CameraArray


def make_sampler(name: str, spp: int) -> mi.Sampler:
    """A Mitsuba sampler; multijitter and ldsampler round spp to a count they can
    stratify (the caller reads it back with ``sample_count()``)."""
    with mitsuba_warnings_off():
        return mi.load_dict({"type": name, "sample_count": spp})


def exact_sampler(name: str, spp: int) -> mi.Sampler:
    """The sampler ``name`` if it keeps ``spp`` as it is, else the independent one."""
    sampler = make_sampler(name, spp)
    return sampler if sampler.sample_count() == spp else make_sampler("independent", spp)


def largest_exact_count(name: str, limit: int) -> int:
    """The largest spp <= limit (>= 1) that sampler ``name`` stratifies without
    rounding it.  Candidates: squares, a(a + 1) (multijitter) and powers of two."""
    limit = max(1, int(limit))
    if name == "independent":
        return limit
    candidates = {a * a for a in range(1, math.isqrt(limit) + 1)}
    candidates |= {a * (a + 1) for a in range(1, math.isqrt(limit) + 1)}
    candidates |= {1 << b for b in range(limit.bit_length())}
    for n in sorted((c for c in candidates if c <= limit), reverse=True):
        if make_sampler(name, n).sample_count() == n:
            return n
    return 1


@dataclass
class NativeSamples:
    """One chunk of native samples (all arrays have one entry per lane)."""

    observer: mi.UInt32
    pixel: mi.UInt32  # global pixel index
    film: mi.Point2f  # film position in pixels
    lens: mi.Point2f  # canonical aperture sample in [0, 1)^2
    count: int
    #: Native density of each lane's pixel, n(p) / n_ref (1 for uniform passes).
    density: mi.Float | float = 1.0


def chunks(total_lanes: int, spp: int, max_lanes: int) -> Iterator[tuple[int, int]]:
    """(start, count) ranges of whole pixels covering ``total_lanes``."""
    per_chunk = max(spp, (max_lanes // spp) * spp)
    for start in range(0, total_lanes, per_chunk):
        yield start, min(per_chunk, total_lanes - start)


def chunk_seed(seed: int, pass_index: int, chunk_index: int) -> int:
    """A 32-bit seed for one chunk of one pass (distinct for every triple)."""
    x = (seed * 0x9E3779B1 + pass_index * 0x85EBCA77 + chunk_index * 0xC2B2AE3D) & 0xFFFFFFFF
    x ^= x >> 16
    x = (x * 0x7FEB352D) & 0xFFFFFFFF
    x ^= x >> 15
    return x


def native_samples(
    cameras: CameraArray, sampler: mi.Sampler, spp: int, start: int, count: int, seed: int
) -> NativeSamples:
    """Seed ``sampler`` for lanes [start, start + count) and draw film and lens samples."""
    lane = _seeded_lanes(sampler, spp, start, count, seed)
    pixel = lane // dr.opaque(mi.UInt32, spp)
    return _samples_in(cameras, sampler, pixel, count, 1.0)


def mapped_samples(
    cameras: CameraArray,
    sampler: mi.Sampler,
    cumulative: mi.UInt32,
    density: mi.Float,
    start: int,
    count: int,
    seed: int,
) -> NativeSamples:
    """Native samples of an adaptive pass: global pixel p owns lanes
    [C(p), C(p) + n(p)), with C the exclusive prefix sum of the sample map.

    The sampler must not assume a fixed count per pixel (use ``independent``).
    """
    lane = _seeded_lanes(sampler, 1, start, count, seed)
    n = dr.width(cumulative)
    # Largest p with C(p) <= lane.
    pixel = dr.binary_search(0, n, lambda i: dr.gather(mi.UInt32, cumulative, i) <= lane)
    pixel = mi.UInt32(dr.maximum(pixel, 1) - 1)
    return _samples_in(cameras, sampler, pixel, count, dr.gather(mi.Float, density, pixel))


def _seeded_lanes(sampler: mi.Sampler, per_pixel: int, start: int, count: int, seed: int):
    """Seed ``sampler`` for lanes [start, start + count); return the lane indices.

    The sampler stratifies over the ``per_pixel`` consecutive lanes of a pixel
    only if told how many there are (as Mitsuba's own render does).
    """
    sampler.set_samples_per_wavefront(per_pixel)
    sampler.seed(dr.opaque(mi.UInt32, seed), count)
    return dr.arange(mi.UInt32, count) + dr.opaque(mi.UInt32, start)


def _samples_in(cameras: CameraArray, sampler: mi.Sampler, pixel, count: int, density):
    """Film point (in the pixel, by its observer's filter) and lens sample per lane."""
    k, x, y = cameras.pixel_of(pixel)
    corner = mi.Point2f(mi.Float(x), mi.Float(y))
    film = corner + cameras.film_offset(k, sampler.next_2d())
    # x + u with u < 1 can round up to x + 1 in float32 (24 + 0.99999994 = 25):
    # keep box samples inside their own pixel (one ulp below its far edge).
    far = corner + 1.0
    inside = dr.minimum(film, far - far * 2.0**-23)
    film = (
        dr.select(dr.gather(mi.Bool, cameras.tent, k), film, inside) if cameras.any_tent else inside
    )
    lens = sampler.next_2d() if cameras.has_lens else mi.Point2f(0.5)
    return NativeSamples(
        observer=k, pixel=pixel, film=film, lens=lens, count=count, density=density
    )
