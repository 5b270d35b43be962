"""Pair lanes: one lane per (prefix q, member observer k) that may share it.

The staged layout (:mod:`mvpt.integrators.multiview`) hands each of a chunk's
Q shareable prefixes to some of its M member observers; a *pair lane* holds
one (prefix, member).  Each prefix owns a segment of consecutive lanes,

    lanes [offset[q], offset[q] + count[q]),  its members in ascending slot order,

``native[q]`` being the lane of its own observer l.  Segments are built from
lists of observers per prefix (:meth:`PairLanes.from_lists`: the
:class:`~mvpt.sharing.cull.ViewCull` bin of its hit, or every member) and
shrunk to the lanes that pass the cheap tests (:meth:`PairLanes.compress`),
so the per-pair work of a prefix is proportional to the observers that may
see it, not to M.

Sums over the members of each prefix (MIS denominators, mixture pdfs) and
the choice of one member are symbolic loops over each prefix's own segment,
on Q lanes; they add the members in slot order, so skipping lanes whose
terms are 0 changes no sum by a bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi


@dataclass
class PairLanes:
    P: int  # prefixes (Q of the chunk)
    M: int  # member observers of the chunk (most lanes a prefix can have)
    p: mi.UInt32  # prefix of each lane
    k: mi.UInt32  # observer of each lane
    offset: mi.UInt32  # first lane of each prefix
    count: mi.UInt32  # lanes of each prefix (>= 1: its native lane)
    native: mi.UInt32  # the lane of each prefix's own observer
    #: Whether only lanes that pass the cheap tests are left (:meth:`compress`).
    compacted: bool = False

    @property
    def lanes(self) -> int:
        return dr.width(self.p)

    @staticmethod
    def from_lists(
        P: int,
        M: int,
        entries: mi.UInt32,
        start: mi.UInt32,
        length: mi.UInt32,
        native_k: mi.UInt32,
    ) -> PairLanes:
        """Segments from one sorted observer list per prefix (``entries[start[q] :
        start[q] + length[q]]``) with the prefix's native observer ``native_k[q]``
        inserted in its place where the list lacks it."""
        # pos: where l is or would go in its list (a binary search per prefix).
        lo, hi = mi.UInt32(start), start + length
        for _ in range(max(1, int(M).bit_length() + 1)):
            active = lo < hi
            mid = (lo + hi) >> 1
            go_right = active & (dr.gather(mi.UInt32, entries, mid, active) < native_k)
            lo = dr.select(go_right, mid + 1, lo)
            hi = dr.select(active & ~go_right, mid, hi)
        end = start + length
        present = (lo < end) & (dr.gather(mi.UInt32, entries, lo, lo < end) == native_k)
        pos = lo - start
        count = length + dr.select(present, 0, 1)
        dr.eval(count, pos, present)
        offset = dr.prefix_sum(count)
        total = _last(offset) + _last(count)
        # The prefix of lane e: count the segment starts at or before e.
        marks = dr.zeros(mi.UInt32, total)
        dr.scatter_add(marks, 1, offset)
        p = dr.cumsum(marks) - 1
        r = dr.arange(mi.UInt32, total) - dr.gather(mi.UInt32, offset, p)
        pos_e = dr.gather(mi.UInt32, pos, p)
        missing = ~dr.gather(mi.Bool, present, p)
        start_e = dr.gather(mi.UInt32, start, p)
        # Lists lacking l: l at pos, the entries after it one lane later.
        at = start_e + dr.select(missing & (r > pos_e), r - 1, r)
        is_native_slot = missing & (r == pos_e)
        k = dr.select(
            is_native_slot,
            dr.gather(mi.UInt32, native_k, p),
            dr.gather(mi.UInt32, entries, at, ~is_native_slot),
        )
        dr.eval(p, k)
        return PairLanes(P=P, M=M, p=p, k=k, offset=offset, count=count, native=offset + pos)

    def compress(self, keep: mi.Bool) -> PairLanes:
        """The lanes ``keep`` only (every native lane must be kept), segments and
        their order as they were."""
        keep = mi.Bool(keep)
        dr.eval(keep)
        before = dr.prefix_sum(mi.UInt32(keep))  # kept lanes before each lane
        last = self.offset + self.count - 1
        offset = dr.gather(mi.UInt32, before, self.offset)
        count = dr.gather(mi.UInt32, before, last) + mi.UInt32(dr.gather(mi.Bool, keep, last))
        count -= offset
        native = dr.gather(mi.UInt32, before, self.native)
        idx = dr.compress(keep)
        p = dr.gather(mi.UInt32, self.p, idx)
        k = dr.gather(mi.UInt32, self.k, idx)
        dr.eval(offset, count, native, p, k)
        return PairLanes(self.P, self.M, p, k, offset, count, native, compacted=True)

    def index(self, q: mi.UInt32, i: mi.UInt32) -> mi.UInt32:
        """Lane of prefix q's i-th member."""
        return dr.gather(mi.UInt32, self.offset, q) + i

    def member_sums(self, *values: mi.Float) -> tuple[mi.Float, ...]:
        """Per prefix, sum over its lanes of each array in ``values``."""
        first, n = self.offset, self.count

        def body(i, *acc):
            e = first + i
            sums = (a + dr.gather(mi.Float, v, e) for a, v in zip(acc, values, strict=True))
            return (i + 1, *sums)

        state = (mi.UInt32(0), *(mi.Float(0.0) for _ in values))
        out = dr.while_loop(state, lambda i, *acc: i < n, body, label="mvpt member sums")
        return tuple(out[1:])

    def choose(self, selected: mi.Bool, u: mi.Float) -> tuple[mi.UInt32, mi.UInt32]:
        """Per prefix: the number n of selected members, and the lane of the
        floor(u n)-th selected one in slot order (uniform over them for u
        uniform in [0, 1))."""
        first, length = self.offset, self.count

        def count(i, n):
            return i + 1, n + mi.UInt32(dr.gather(mi.Bool, selected, first + i))

        _, n = dr.while_loop(
            (mi.UInt32(0), mi.UInt32(0)), lambda i, n: i < length, count, label="mvpt count"
        )
        pick = dr.minimum(mi.UInt32(u * mi.Float(n)), dr.maximum(n, 1) - 1)

        def find(i, seen, lane):
            e = first + i
            s = dr.gather(mi.Bool, selected, e)
            lane = dr.select(s & (seen == pick), e, lane)
            return i + 1, seen + mi.UInt32(s), lane

        _, _, lane = dr.while_loop(
            (mi.UInt32(0), mi.UInt32(0), mi.UInt32(first)),
            lambda i, seen, lane: i < length,
            find,
            label="mvpt choose member",
        )
        return n, lane


def _last(x: mi.UInt32) -> int:
    return int(dr.gather(mi.UInt32, x, dr.width(x) - 1)[0]) if dr.width(x) else 0
