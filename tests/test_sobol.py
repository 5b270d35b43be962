"""The Sobol points of mvpt.integrators.sobol: nets, kept by the scramble, the
first vertex's samples stratified jointly with the film point, and uniform and
independent over renders (so unbiased)."""

import itertools

import mitsuba as mi
import numpy as np
import pytest
from mcstats import assert_uniform_and_independent

from mvpt.integrators import sobol as S
from mvpt.integrators.wavefront import stratified_offsets


def _fractions(index: np.ndarray, dim: int) -> np.ndarray:
    return np.array(S.sobol(mi.UInt32(index.astype(np.uint32)), dim), dtype=np.uint64)


def _t_value(words: np.ndarray) -> int:
    """The smallest t such that every elementary box of volume 2^(t - m) holds
    2^t of the 2^m points; ``words``: (2^m, s) 32-bit fractions."""
    n, s = words.shape
    m = int(np.log2(n))
    assert 2**m == n
    for t in range(m + 1):
        ok = True
        for parts in itertools.product(range(m - t + 1), repeat=s):
            if sum(parts) != m - t:
                continue
            cell = np.zeros(n, dtype=np.uint64)
            for c, a in enumerate(parts):
                cell = (cell << np.uint64(a)) | (words[:, c] >> np.uint64(32 - a) if a else 0)
            counts = np.bincount(cell.astype(np.int64), minlength=2 ** (m - t))
            if counts.min() != 2**t:
                ok = False
                break
        if ok:
            return t
    return m


def test_direction_numbers_are_sobols():
    """The first generator columns of dimensions 1-3 as published (Joe and Kuo;
    the same as Burley 2020, listing 1)."""
    assert S.DIRECTIONS[1][:4] == (0x80000000, 0xC0000000, 0xA0000000, 0xF0000000)
    assert S.DIRECTIONS[2][:8] == (
        0x80000000, 0xC0000000, 0x60000000, 0x90000000,
        0xE8000000, 0x5C000000, 0x8E000000, 0xC5000000,
    )  # fmt: skip
    assert S.DIRECTIONS[3][:8] == (
        0x80000000, 0xC0000000, 0x20000000, 0x50000000,
        0xF8000000, 0x74000000, 0xA2000000, 0x93000000,
    )  # fmt: skip


@pytest.mark.parametrize("m", [4, 6, 8])
def test_the_points_are_nets(m):
    """Film (0, 1): a (0, m, 2)-net; the bounce sample a (t <= 1, m, 2)-net,
    the light sample t <= 2; with the film's x or y, each a 3D net with t <= 3
    (the samples whose film point lies in a part of the pixel are spread over
    the light and the lobe)."""
    index = np.arange(2**m)
    u = {d: _fractions(index, d) for d in range(8)}
    assert _t_value(np.stack([u[0], u[1]], axis=1)) == 0
    # (Measured at 2^4, 2^6, 2^8 points: bounce 0, 1, 1; light 0, 2, 2.)
    for (a, b), bound in ((S.BOUNCE_DIMS, 1), (S.LIGHT_DIMS, 2)):
        assert _t_value(np.stack([u[a], u[b]], axis=1)) <= bound
        for film in (0, 1):
            assert _t_value(np.stack([u[film], u[a], u[b]], axis=1)) <= 3


@pytest.mark.parametrize("m", [2, 3, 4])
def test_few_light_samples_are_stratified(m):
    """A pixel's first 4, 8 and 16 light samples are a (0, m, 2)-net: the few
    samples of a short render or of a pixel's extra paths (mvpt.integrators.
    unshared) each fall in their own stratum of the light's sample square.
    The broken twin: the pair (4, 5) it replaced, a (2, 3, 2)-net at 8 points
    (docs/derivations.md)."""
    index = np.arange(2**m)
    a, b = S.LIGHT_DIMS
    assert _t_value(np.stack([_fractions(index, a), _fractions(index, b)], axis=1)) == 0
    old = np.stack([_fractions(index, 4), _fractions(index, 5)], axis=1)
    assert m == 4 or _t_value(old) > 0  # (the broken twin: the old pair)


def test_the_scramble_keeps_the_nets():
    """Owen-scrambled with random seeds, the points keep their t-values."""
    m = 6
    index = np.arange(2**m)
    rng = np.random.default_rng(1)
    for d in (2, 3):
        raw = _fractions(index, d)
        for _ in range(3):
            seed = mi.UInt32(int(rng.integers(2**32)))
            other = _fractions(index, 5 - d)
            scrambled = np.array(S.owen_scramble(mi.UInt32(raw.astype(np.uint32)), seed))
            pair = np.stack([scrambled.astype(np.uint64), other], axis=1)
            assert _t_value(pair) == _t_value(np.stack([raw, other], axis=1))


def test_cut_parts_of_a_pixel_are_stratified():
    """What the multi-view method relies on: of one pixel's 64 samples, the 32
    whose film point lies in the left (or right) half of the pixel are a
    (t <= 1, 5, 2)-net in the bounce sample; with the multijitter-like random
    pairing of film and bounce they would be a random half of its strata."""
    index = mi.UInt32(np.arange(64, dtype=np.uint32))
    pixel = mi.UInt32(np.full(64, 9, dtype=np.uint32))
    for seed in range(4):
        film = stratified_offsets(pixel, mi.UInt32(0), index, seed, per_pixel=True, bits=6)
        bounce = S.vertex_samples(pixel, index, seed, bits=6).bounce
        x = np.array(film.x)
        words = (np.array([np.array(bounce.x), np.array(bounce.y)]).T * 2**24).astype(np.uint64)
        words <<= np.uint64(8)
        for half in (x < 0.5, x >= 0.5):
            assert half.sum() == 32
            assert _t_value(words[half]) <= 1


def _coordinates(v: S.VertexSamples) -> np.ndarray:
    """(lanes, 3, 2): light, bounce, (lobe, member)."""
    pairs = [(v.light.x, v.light.y), (v.bounce.x, v.bounce.y), (v.lobe, v.member)]
    return np.array([[np.array(a), np.array(b)] for a, b in pairs]).transpose(2, 0, 1)


def _over_renders(n: int) -> np.ndarray:
    """(n, 3, 2): sample 5 of pixel 3 in n renders (sequence seeds)."""
    return np.concatenate(
        [
            _coordinates(S.vertex_samples(mi.UInt32(3), mi.UInt32(5), seed, bits=8))
            for seed in range(n)
        ]
    )


def test_vertex_samples_are_uniform_and_independent_over_renders():
    """One sample's light, bounce, lobe and member samples over 512 renders:
    each uniform and all uncorrelated, so each path is distributed as with
    independent samples; also over pixels within one render."""
    assert_uniform_and_independent(_over_renders(512))
    pixels = mi.UInt32(np.arange(4096, dtype=np.uint32))
    assert_uniform_and_independent(_coordinates(S.vertex_samples(pixels, mi.UInt32(5), 11, 8)))


def test_a_fixed_scramble_is_detected(monkeypatch):
    """The same scramble in every render: not uniform over renders."""
    monkeypatch.setattr(S, "BROKEN_SCRAMBLE", True)
    with pytest.raises(AssertionError):
        assert_uniform_and_independent(_over_renders(512))
