"""Pair-lane bookkeeping (mvpt.sharing.pairs): exact indices, sums and member choice."""

import mitsuba as mi
import numpy as np
import pytest

from mvpt.sharing.pairs import PairLanes


@pytest.mark.parametrize(
    "P, M",
    [
        (1, 1),
        (1, 9),
        (7, 3),
        (16, 2),
        (1000, 25),
        (123_457, 9),
        (1_048_579, 3),
        (3, 1_398_101),
        (41, 64),
    ],
)
def test_lane_indices_are_exact(P, M):
    """lane e = slot * P + p, computed without integer division: every lane exact.

    (41, 64) needs the upward correction: the float estimate of e // P falls
    one short there for some lanes.
    """
    pairs = PairLanes.make(P, M)
    e = np.arange(P * M, dtype=np.int64)
    assert np.array_equal(np.array(pairs.p), e % P)
    assert np.array_equal(np.array(pairs.slot), e // P)
    assert np.array_equal(np.array(pairs.index(pairs.p, pairs.slot)), e)


def test_member_sums_and_choice():
    rng = np.random.default_rng(3)
    P, M = 1001, 7
    pairs = PairLanes.make(P, M)
    values = rng.random(P * M).astype(np.float32)
    selected = rng.random(P * M) < 0.5
    selected[:P] = True  # slot 0 is always selected: every prefix has a member
    (sums,) = pairs.member_sums(mi.Float(values))
    grid = values.reshape(M, P)
    assert np.allclose(np.array(sums), grid.sum(axis=0), rtol=1e-5)

    u = rng.random(P).astype(np.float32)
    n, member = pairs.choose(mi.Bool(selected), mi.Float(u))
    sel = selected.reshape(M, P)
    assert np.array_equal(np.array(n), sel.sum(axis=0))
    for p in range(P):
        slots = np.flatnonzero(sel[:, p])
        pick = min(int(np.float32(u[p] * np.float32(len(slots)))), len(slots) - 1)
        assert int(np.array(member)[p]) == slots[pick]
