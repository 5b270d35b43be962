"""Native samples: the wavefront of (observer, pixel, sample) lanes.

Lane ``i`` of the global index space ``[0, total_pixels * spp)`` belongs to the
global pixel ``i // spp`` (observers' pixels concatenated, see
:class:`~mvpt.camera.CameraArray`) and is its sample ``i % spp``; Mitsuba's
samplers stratify over the ``spp`` consecutive lanes of a pixel, exactly as in
Mitsuba's own ``render``.  A pass is split into chunks of whole pixels to
bound memory; each chunk reseeds the sampler.

Motion passes trace one time step after another, with a few samples per pixel
each; a sampler seeded per step cannot stratify a pixel's film points across
the steps.  Their film points come from :func:`stratified_offsets` instead: a
Sobol (0, 2)-sequence over the pass's samples, randomly shifted per pixel.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np

from ..arrays import exclusive_sums, jit_array
from ..backend import mitsuba_warnings_off
from ..camera import CameraArray
from .sobol import VertexSamples, sobol, unit_float, vertex_samples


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
    #: Uniform passes: each lane's number j among its pixel's spp samples of
    #: the pass (for mvpt.integrators.view_patterns); None in mapped passes.
    sample: mi.UInt32 | None = None
    #: With vertex strata: the seed of the first vertex's samples on the
    #: pixels' sequences (mvpt.integrators.sobol), each lane's index in its
    #: pixel's sequence and a bound 2^bits on those; None: the sampler's.
    vertex_seed: int | None = None
    index: mi.UInt32 | None = None
    index_bits: int = 32

    def vertex(self, lanes: mi.UInt32 | None = None) -> VertexSamples | None:
        """The first vertex's samples of every lane, or of
        ``lanes`` only (computed there, in the kernel that uses them: gathered
        from all lanes they took a kernel of their own); None: the sampler's."""
        if self.vertex_seed is None:
            return None
        pixel, index = self.pixel, self.index
        if lanes is not None:
            pixel, index = dr.gather(mi.UInt32, pixel, lanes), dr.gather(mi.UInt32, index, lanes)
        return vertex_samples(pixel, index, self.vertex_seed, self.index_bits)

    def on_sequence(self, sequence_seed: int, index: mi.UInt32, bits: int) -> None:
        """Take the first vertex's samples from points ``index`` (< 2^bits) of the
        film points' sequence ``sequence_seed`` (vertex strata)."""
        self.vertex_seed = chunk_seed(sequence_seed, 1, 0)
        self.index, self.index_bits = index, bits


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
    cameras: CameraArray,
    sampler: mi.Sampler,
    spp: int,
    start: int,
    count: int,
    seed: int,
    strata: tuple[int, int, bool] | None = None,
    vertex_strata: bool = False,
) -> NativeSamples:
    """Seed ``sampler`` for lanes [start, start + count) and draw film and lens samples.

    ``strata`` = (sequence seed, index of this pass's first sample in the
    sequence, one pattern per pixel?): the film points come from
    :func:`stratified_offsets`, sample j of a pixel in this pass being point
    ``first + j`` of its sequence, so that a pixel's film points are
    stratified over all the passes that continue one sequence, not only
    within a pass as the sampler stratifies them.  With ``vertex_strata``
    (and ``strata``) the first vertex's light, bounce and lobe samples come from the
    same points of the sequence (:func:`~mvpt.integrators.sobol.vertex_samples`).
    """
    lane = _seeded_lanes(sampler, spp, start, count, seed)
    spp_opaque = dr.opaque(mi.UInt32, spp)
    pixel = lane // spp_opaque
    sample = lane - pixel * spp_opaque
    if strata is None:
        samples = _samples_in(cameras, sampler, pixel, count, 1.0)
    else:
        sequence_seed, first, per_pixel = strata
        where = cameras.pixel_of(pixel)
        k = where[0]
        local = pixel - dr.gather(mi.UInt32, cameras.pixel_offset, k)
        index = sample + dr.opaque(mi.UInt32, first)
        bits = int(first + spp - 1).bit_length()
        film_u = stratified_offsets(local, k, index, sequence_seed, per_pixel, bits)
        samples = _samples_in(cameras, sampler, pixel, count, 1.0, film_u, where)
        if vertex_strata:
            samples.on_sequence(sequence_seed, index, bits)
    samples.sample = sample
    return samples


@dataclass
class FilmStrata:
    """Where the film points of a mapped pass (motion step, adaptive pass) lie
    on their sequences (:func:`stratified_offsets`)."""

    seed: int  # the sequence seed (of the render, or of the half film)
    stream: mi.UInt32  # the sequence of each observer, (K,)
    first: mi.UInt32  # index of the first sample of this pass: (K,) or per global pixel
    first_by_pixel: bool  # which of the two ``first`` is
    per_pixel: bool  # one pattern per pixel (else one per stream)
    bits: int  # every index is below 2^bits
    #: The first vertex's samples from the same points of the sequence too
    #: (:func:`~mvpt.integrators.sobol.vertex_samples`; else the sampler's).
    vertex: bool = False


def mapped_samples(
    cameras: CameraArray,
    sampler: mi.Sampler,
    cumulative: mi.UInt32,
    density: mi.Float,
    start: int,
    count: int,
    seed: int,
    strata: FilmStrata | None = None,
) -> NativeSamples:
    """Native samples of an adaptive pass: global pixel p owns lanes
    [C(p), C(p) + n(p)), with C the exclusive prefix sum of the sample map.

    The sampler must not assume a fixed count per pixel (use ``independent``).
    With ``strata`` the film points come from :func:`stratified_offsets`:
    motion steps (``first`` per observer: all pixels of a stream count up
    together) and adaptive passes (``first`` per pixel).
    """
    lane = _seeded_lanes(sampler, 1, start, count, seed)
    n = dr.width(cumulative)
    # Largest p with C(p) <= lane.
    pixel = dr.binary_search(0, n, lambda i: dr.gather(mi.UInt32, cumulative, i) <= lane)
    pixel = mi.UInt32(dr.maximum(pixel, 1) - 1)
    where = cameras.pixel_of(pixel)
    film_u = None
    if strata is not None:
        k = where[0]
        first = dr.gather(mi.UInt32, strata.first, pixel if strata.first_by_pixel else k)
        index = lane - dr.gather(mi.UInt32, cumulative, pixel) + first
        local = pixel - dr.gather(mi.UInt32, cameras.pixel_offset, k)
        stream_k = dr.gather(mi.UInt32, strata.stream, k)
        film_u = stratified_offsets(
            local, stream_k, index, strata.seed, strata.per_pixel, strata.bits
        )
    density = dr.gather(mi.Float, density, pixel)
    samples = _samples_in(cameras, sampler, pixel, count, density, film_u, where)
    if strata is not None and strata.vertex:
        samples.on_sequence(strata.seed, index, strata.bits)
    return samples


def counted_samples(
    cameras: CameraArray,
    sampler: mi.Sampler,
    counts: np.ndarray,
    first: np.ndarray,
    sequence_seed: int,
    seed: int,
    pass_index: int,
    chunk_base: int,
    max_lanes: int,
    vertex_strata: bool = False,
) -> Iterator[NativeSamples]:
    """A pass that gives global pixel q ``counts[q]`` film points, points
    ``first[q]``, ``first[q] + 1``, ... of q's own sequence (one pattern per
    pixel, :func:`stratified_offsets`), density 1, in chunks of at most
    ``max_lanes`` lanes (chunk c seeded by ``chunk_seed(seed, pass_index,
    chunk_base + c)``); with ``vertex_strata`` the first vertex's samples on
    the same points of the sequence.  For the estimators with a map of their
    own (mvpt.integrators.seen_emission, mvpt.integrators.unshared)."""
    cumulative = exclusive_sums(mi.UInt32, counts)
    ends = first.astype(np.int64) + counts
    bits = max(1, int(ends.max() - 1).bit_length())
    observers = jit_array(mi.UInt32, np.arange(len(cameras.observers)))
    # (A copy: the callers update their counters in place.)
    first_ids = jit_array(mi.UInt32, first)
    strata = FilmStrata(sequence_seed, observers, first_ids, True, True, bits, vertex_strata)
    density = dr.full(mi.Float, 1.0, cameras.pixel_total)
    lanes = int(counts.sum(dtype=np.int64))
    for ci, (start, count) in enumerate(chunks(lanes, 1, max_lanes)):
        chunk = chunk_seed(seed, pass_index, chunk_base + ci)
        yield mapped_samples(cameras, sampler, cumulative, density, start, count, chunk, strata)


def stratified_offsets(
    pixel: mi.UInt32,
    stream: mi.UInt32,
    index: mi.UInt32,
    pass_seed: int,
    per_pixel: bool = True,
    bits: int = 32,
) -> mi.Point2f:
    """Canonical film sample number ``index`` of a pixel in a sequence: point
    ``index`` of the 2D Sobol (0, 2)-sequence, digitally shifted (XOR) by a
    random 32-bit pair per stream and sequence seed, and per pixel if
    ``per_pixel``.  Each point is uniform on [0, 1)^2 (the shift), so every
    estimator stays unbiased; the first 2^m points of a pixel are a
    (0, m, 2)-net: one in each of the 2^m cells of every 2^a x 2^b grid with
    a + b = m (a light's border crossing the pixel is sampled by its area,
    not by chance).  ``pixel`` is the pixel within its film and ``stream``
    its sequence (one per observer, or per group of coincident observers,
    whose leader changes from step to step).

    One pattern for all the pixels of a stream (``per_pixel`` False) is what
    the multi-view method wants: a shift that is locally a translation of the
    film (a stereo pair, a camera grid) maps the parts of the neighbouring
    pixels of view j that land in pixel q of view k onto one whole, toroidally
    shifted copy of the pattern, so q gets exactly n well spread samples from
    j, not four pieces of four independent patterns whose counts vary.  The
    cost is that film-point errors are correlated between pixels (as with a
    fixed supersampling pattern), which changes no pixel's variance.

    ``bits``: every index is below 2^bits (the Sobol loop runs over that many
    bits; 32 always works).
    """
    key = mi.UInt64(stream) << 32
    seq = (key | mi.UInt64(pixel)) if per_pixel else key
    rng = mi.PCG32(size=1, initstate=dr.opaque(mi.UInt64, pass_seed), initseq=seq)
    # Sobol dimensions 0 (van der Corput) and 1: a (0, 2)-sequence.
    x = sobol(index, 0) ^ rng.next_uint32()
    y = sobol(index, 1, bits) ^ rng.next_uint32()
    return mi.Point2f(unit_float(x), unit_float(y))


def _seeded_lanes(sampler: mi.Sampler, per_pixel: int, start: int, count: int, seed: int):
    """Seed ``sampler`` for lanes [start, start + count); return the lane indices.

    The sampler stratifies over the ``per_pixel`` consecutive lanes of a pixel
    only if told how many there are (as Mitsuba's own render does).
    """
    sampler.set_samples_per_wavefront(per_pixel)
    sampler.seed(dr.opaque(mi.UInt32, seed), count)
    return dr.arange(mi.UInt32, count) + dr.opaque(mi.UInt32, start)


def _samples_in(
    cameras: CameraArray, sampler: mi.Sampler, pixel, count: int, density, film_u=None, where=None
):
    """Film point (in the pixel, by its observer's filter) and lens sample per lane;
    the canonical film sample from the sampler unless ``film_u`` gives it.
    ``where``: ``cameras.pixel_of(pixel)`` if the caller has it already."""
    k, x, y = cameras.pixel_of(pixel) if where is None else where
    corner = mi.Point2f(mi.Float(x), mi.Float(y))
    u = sampler.next_2d()  # drawn anyway: the lens sample keeps its dimension
    film = corner + cameras.film_offset(k, u if film_u is None else film_u, x, y)
    # x + u with u < 1 can round up to x + 1 in float32 (24 + 0.99999994 = 25):
    # keep box samples inside their own pixel (one ulp below its far edge).
    far = corner + 1.0
    inside = dr.minimum(film, far - far * 2.0**-23)
    film = (
        dr.select(dr.gather(mi.Bool, cameras.wide, k), film, inside)
        if cameras.filters.any
        else inside
    )
    lens = sampler.next_2d() if cameras.has_lens else mi.Point2f(0.5)
    return NativeSamples(
        observer=k, pixel=pixel, film=film, lens=lens, count=count, density=density
    )
