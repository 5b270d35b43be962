"""Pair lanes: one lane per (prefix p, member slot i) of a chunk.

A chunk of P prefixes shared among its M member observers has ``P * M`` pair
lanes, laid out slot-major: lane ``e = i * P + p``.  Consecutive lanes are
then consecutive prefixes (neighbouring film samples) seen by the same
observer, so the shadow rays of a SIMD packet run from nearby points to one
camera (coherent packets, which Embree traces faster than packets of one
point seen by several cameras), and the splats of a packet land in nearby
pixels of one film.

Sums over the members of each prefix (MIS denominators, mixture pdfs) and the
choice of one member are symbolic loops over the M slots, on P lanes.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi


@dataclass
class PairLanes:
    P: int  # prefixes
    M: int  # member observers
    p: mi.UInt32  # prefix of each pair lane
    slot: mi.UInt32  # member slot of each pair lane

    @staticmethod
    def make(P: int, M: int) -> PairLanes:
        e = dr.arange(mi.UInt32, P * M)
        # i = e // P without integer division (scalarised on CPUs; P varies per
        # chunk, so it cannot be a compile-time constant): a float estimate,
        # within one of the truth, then one correction step either way.
        P_ = dr.opaque(mi.UInt32, P)
        i = mi.UInt32(mi.Float(e) * dr.opaque(mi.Float, 1.0 / P))
        p = mi.Int32(e) - mi.Int32(i * P_)
        i = dr.select(p < 0, i - 1, i)
        p = dr.select(p < 0, p + mi.Int32(P_), p)
        i = dr.select(p >= mi.Int32(P_), i + 1, i)
        p = dr.select(p >= mi.Int32(P_), p - mi.Int32(P_), p)
        return PairLanes(P=P, M=M, p=mi.UInt32(p), slot=i)

    def index(self, p: mi.UInt32, slot: mi.UInt32) -> mi.UInt32:
        """Pair lane of prefix p and member slot ``slot``."""
        return slot * dr.opaque(mi.UInt32, self.P) + p

    def member_sums(self, *values: mi.Float) -> tuple[mi.Float, ...]:
        """Per prefix, sum over its M pair lanes of each array in ``values``."""
        p = dr.arange(mi.UInt32, self.P)
        stride = dr.opaque(mi.UInt32, self.P)
        M = self.M

        def body(i, *acc):
            e = i * stride + p
            return (
                i + 1,
                *(a + dr.gather(mi.Float, v, e) for a, v in zip(acc, values, strict=True)),
            )

        state = (mi.UInt32(0), *(mi.Float(0.0) for _ in values))
        out = dr.while_loop(state, lambda i, *acc: i < M, body, label="mvpt member sums")
        return tuple(out[1:])

    def choose(self, selected: mi.Bool, u: mi.Float) -> tuple[mi.UInt32, mi.UInt32]:
        """Per prefix: the number n of selected members, and the slot of the
        floor(u n)-th selected one (uniform over them for u uniform in [0, 1))."""
        p = dr.arange(mi.UInt32, self.P)
        stride = dr.opaque(mi.UInt32, self.P)
        M = self.M

        def count(i, n):
            return i + 1, n + mi.UInt32(dr.gather(mi.Bool, selected, i * stride + p))

        _, n = dr.while_loop(
            (mi.UInt32(0), mi.UInt32(0)), lambda i, n: i < M, count, label="mvpt count"
        )
        pick = dr.minimum(mi.UInt32(u * mi.Float(n)), dr.maximum(n, 1) - 1)

        def find(i, seen, member):
            s = dr.gather(mi.Bool, selected, i * stride + p)
            member = dr.select(s & (seen == pick), i, member)
            return i + 1, seen + mi.UInt32(s), member

        _, _, member = dr.while_loop(
            (mi.UInt32(0), mi.UInt32(0), mi.UInt32(0)),
            lambda i, seen, member: i < M,
            find,
            label="mvpt choose member",
        )
        return n, member
