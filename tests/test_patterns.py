"""The shared vertex's patterns (mvpt.integrators.view_patterns): stratified across the
views of a pass, and uniform and independent over renders (so unbiased)."""

import mitsuba as mi
import numpy as np
import pytest
from mcstats import assert_uniform_and_independent

from mvpt.integrators import view_patterns as patterns
from mvpt.integrators.view_patterns import BOUNCE, LIGHT, ViewPatterns


def _points(pattern: ViewPatterns, dim: int, views, samples) -> np.ndarray:
    """(len(views) * len(samples), 2): the points of the given views' samples."""
    k = np.repeat(np.asarray(views, dtype=np.uint32), len(samples))
    j = np.tile(np.asarray(samples, dtype=np.uint32), len(views))
    u = pattern.point(dim, mi.UInt32(k), mi.UInt32(j))
    return np.array([np.array(u.x), np.array(u.y)]).T


def _is_net(points: np.ndarray) -> bool:
    """Every 2^a x 2^b elementary box with 2^(a + b) = len(points) holds one point."""
    m = int(np.log2(len(points)))
    assert 2**m == len(points)
    for a in range(m + 1):
        cells = np.floor(points[:, 0] * 2**a) * 2 ** (m - a) + np.floor(points[:, 1] * 2 ** (m - a))
        if len(np.unique(cells)) != len(points):
            return False
    return True


@pytest.mark.parametrize(("views", "spp"), [(2, 8), (4, 4), (2, 64)])
def test_the_views_of_a_pass_are_one_net(views, spp):
    """Each view's points are a (0, m, 2)-net, and so are all the views' together."""
    for seed in range(3):
        pattern = ViewPatterns(seed, spp, views)
        for dim in (BOUNCE, LIGHT):
            for k in range(views):
                assert _is_net(_points(pattern, dim, [k], range(spp)))
            assert _is_net(_points(pattern, dim, range(views), range(spp)))


def test_samples_and_views_are_paired_at_random():
    """The permutation differs per view and per dimension: sample j of two
    views, or its two dimensions, are not one point shifted."""
    pattern = ViewPatterns(7, 64, 2)
    a = _points(pattern, BOUNCE, [0], range(64))
    b = _points(pattern, BOUNCE, [1], range(64))
    c = _points(pattern, LIGHT, [0], range(64))
    order = [np.argsort(np.floor(x[:, 0] * 64)) for x in (a, b, c)]
    assert not np.array_equal(order[0], order[1])
    assert not np.array_equal(order[0], order[2])


def _over_renders(n_renders: int) -> np.ndarray:
    """(n_renders, 2, 2): sample 3 of view 1 (of 2 views, 16 spp), both dimensions."""
    out = []
    for seed in range(n_renders):
        pattern = ViewPatterns(seed, 16, 2)
        out.append([_points(pattern, dim, [1], [3])[0] for dim in (BOUNCE, LIGHT)])
    return np.array(out)


def test_points_are_uniform_and_independent_over_renders():
    """One sample's two 2D points over 512 renders (pass seeds): each uniform on
    [0, 1)^2, and the dimensions uncorrelated; so each path is distributed as
    with independent samples."""
    assert_uniform_and_independent(_over_renders(512))


def test_a_fixed_shift_is_detected(monkeypatch):
    """The same shift in every render: the points are not uniform over renders."""
    monkeypatch.setattr(patterns, "BROKEN_SHIFT", True)
    with pytest.raises(AssertionError):
        assert_uniform_and_independent(_over_renders(512))
