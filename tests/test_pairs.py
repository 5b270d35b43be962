"""Pair-lane bookkeeping (mvpt.sharing.pairs): segments per prefix, sums and member choice."""

import mitsuba as mi
import numpy as np
import pytest

from mvpt.sharing.pairs import PairLanes


def _lists(rng, P, K, p_in=0.4):
    """Random sorted observer lists per prefix in one entries array, and a
    native observer per prefix (in its list or not)."""
    lists = [np.flatnonzero(rng.random(K) < p_in) for _ in range(P)]
    native = rng.integers(0, K, P)
    entries = np.concatenate(lists).astype(np.uint32) if P else np.zeros(0, np.uint32)
    length = np.array([len(x) for x in lists], dtype=np.uint32)
    start = np.concatenate([[0], np.cumsum(length)[:-1]]).astype(np.uint32)
    return lists, native.astype(np.uint32), entries, start, length


@pytest.mark.parametrize("P, K", [(1, 1), (1, 9), (7, 3), (1000, 25), (4099, 200), (3, 1000)])
def test_segments_from_lists(P, K):
    """Each prefix gets its list with its native observer inserted in order;
    ``native`` is that observer's lane."""
    rng = np.random.default_rng(P * 7 + K)
    lists, native, entries, start, length = _lists(rng, P, K)
    if len(entries) == 0:
        entries = np.zeros(1, np.uint32)  # (a list array may not be empty)
    pairs = PairLanes.from_lists(
        P, K, mi.UInt32(entries), mi.UInt32(start), mi.UInt32(length), mi.UInt32(native)
    )
    want = [np.union1d(lst, [l]).astype(np.uint32) for lst, l in zip(lists, native, strict=True)]
    counts = np.array([len(w) for w in want])
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    assert np.array_equal(np.array(pairs.count), counts)
    assert np.array_equal(np.array(pairs.offset), offsets)
    assert np.array_equal(np.array(pairs.k), np.concatenate(want))
    assert np.array_equal(np.array(pairs.p), np.repeat(np.arange(P), counts))
    assert np.array_equal(np.array(pairs.k)[np.array(pairs.native)], native)


def test_compress_keeps_segments_and_natives():
    rng = np.random.default_rng(5)
    P, K = 2001, 40
    lists, native, entries, start, length = _lists(rng, P, K)
    pairs = PairLanes.from_lists(
        P, K, mi.UInt32(entries), mi.UInt32(start), mi.UInt32(length), mi.UInt32(native)
    )
    k = np.array(pairs.k)
    keep = rng.random(len(k)) < 0.3
    keep[np.array(pairs.native)] = True
    kept = pairs.compress(mi.Bool(keep))
    p = np.array(pairs.p)
    assert np.array_equal(np.array(kept.k), k[keep])
    assert np.array_equal(np.array(kept.p), p[keep])
    counts = np.bincount(p[keep], minlength=P)
    assert np.array_equal(np.array(kept.count), counts)
    assert np.array_equal(np.array(kept.offset), np.concatenate([[0], np.cumsum(counts)[:-1]]))
    assert np.array_equal(np.array(kept.k)[np.array(kept.native)], native)


def test_member_sums_and_choice():
    rng = np.random.default_rng(3)
    P, K = 1001, 12
    lists, native, entries, start, length = _lists(rng, P, K, 0.6)
    pairs = PairLanes.from_lists(
        P, K, mi.UInt32(entries), mi.UInt32(start), mi.UInt32(length), mi.UInt32(native)
    )
    E = len(np.array(pairs.k))
    p = np.array(pairs.p)
    values = rng.random(E).astype(np.float32)
    selected = rng.random(E) < 0.5
    selected[np.array(pairs.native)] = True  # the native member is always selected
    (sums,) = pairs.member_sums(mi.Float(values))
    assert np.allclose(np.array(sums), np.bincount(p, weights=values, minlength=P), rtol=1e-5)

    u = rng.random(P).astype(np.float32)
    n, lane = pairs.choose(mi.Bool(selected), mi.Float(u))
    assert np.array_equal(np.array(n), np.bincount(p[selected], minlength=P))
    for q in range(P):
        lanes = np.flatnonzero(selected & (p == q))
        pick = min(int(np.float32(u[q] * np.float32(len(lanes)))), len(lanes) - 1)
        assert int(np.array(lane)[q]) == lanes[pick]
