"""Pixel filters as Dr.Jit code: film points, their density, splat weights.

A filter is separable: pixel q takes f1(x - c_qx) f1(y - c_qy) of a
contribution at film point (x, y), c_q the pixel's centre, with f1
integrating to one.  Along each axis, native film points of pixel p are
uniform on its square, except in the film's first and last column (row),
whose points are c_p + d with d drawn from p1 and so reach beyond the edge
(:meth:`LaneFilter.offset`).  n samples per pixel put film points at x with
the density n cover(x),

    cover(x, y) = cover1(x, W) cover1(y, H),
    cover1(x, W) = [1 <= x < W - 1] + p1(x - c_0) + p1(x - c_{W-1})  (one p1 term if W = 1).

and a contribution at x splatted with f(x - c_q) / cover(x) to every pixel q
within the filter's radius (:meth:`mvpt.film.Film.splat`) has the
expectation of pixel q's filtered integral, int f(x - c_q) L(x) dx.

Uniform points tile the film, so the splats a pixel takes from its
neighbours' points are as evenly spread as its own: less variance at equal
spp than p1 points in every pixel (docs/derivations.md, "Pixel filters").

=========  ==================================================================
box        f1 = p1 = 1 on [-1/2, 1/2): the pixel's square; cover = 1
tent       f1 = p1 = max(0, 1 - |d|), radius 1 (Mitsuba's ``warp.square_to_tent``)
gaussian   Mitsuba 3's ``gaussian``: f1 = max(0, exp(-d^2 / 2s^2) - e^-8) / A on
           |d| < r = 4s (s the stddev, 0.5 by default; A = s (sqrt(2 pi) E - 8 e^-8),
           E = erf(2 sqrt 2)); p1 the normal density cut at r,
           exp(-d^2 / 2s^2) / (s sqrt(2 pi) E), drawn by inversion,
           d = s sqrt(2) erfinv((2u - 1) E); f1 / p1 <= 1.0011
=========  ==================================================================

Border: an observer with ``sample_border`` (mvpt's default) draws its border
pixels' film points beyond the film's edge, so every pixel takes its whole
filter (Mitsuba's ``sample_border = true``).  Without it (Mitsuba's
default), film points off the film count for nothing and pixel q's filter
is renormalised over the film, f1(d) / N1(q) with N1(q) = int_0^W f1(x - c_q)
dx (:meth:`LaneFilter.footprint`): what Mitsuba's own estimate (sum f L /
sum f over its samples on the film) converges to.  The cover stays the
density of the points drawn.

A kernel's lanes may mix observers and filters: each lane reads its
observer's filter code (:func:`code`) from the film record, and only the
code of the filters some observer has is compiled (:class:`FilterKinds`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi

from .observers import Observer

BOX, TENT, GAUSSIAN = 0, 1, 2
CODES = {"box": BOX, "tent": TENT, "gaussian": GAUSSIAN}
#: Added to a filter's code for observers without sample_border.
CUT = 4

_E = math.erf(2.0 * math.sqrt(2.0))  # the normal's mass within 4 stddev
_BIAS = math.exp(-8.0)  # exp(-r^2 / 2s^2) at r = 4s: Mitsuba's shift to zero
_AREA = math.sqrt(2.0 * math.pi) * _E - 8.0 * _BIAS  # A / s
_MASS = math.sqrt(2.0 * math.pi) * _E  # the cut normal's normaliser / s


def code(obs: Observer) -> int:
    """The film record's filter code of an observer: CODES, plus CUT without sample_border."""
    c = CODES[obs.pixel_filter]
    return c | CUT if c != BOX and not obs.sample_border else c


@dataclass(frozen=True)
class FilterKinds:
    """What the observers of a camera array ask of the kernels (host side)."""

    wide: frozenset[int]  # the filters other than box that some observer has
    reach: float  # the largest radius among them (pixels)
    cut: bool  # some of them without sample_border
    #: The gaussian observers' stddev where they share one (a literal in the
    #: kernels), None where they differ (gathered per lane).
    stddev: float | None

    @classmethod
    def of(cls, observers: list[Observer]) -> FilterKinds:
        wide = [o for o in observers if o.pixel_filter != "box"]
        stddevs = {o.filter_stddev for o in wide if o.pixel_filter == "gaussian"}
        return cls(
            wide=frozenset(CODES[o.pixel_filter] for o in wide),
            reach=max((o.filter_radius for o in wide), default=0.5),
            cut=any(not o.sample_border for o in wide),
            stddev=stddevs.pop() if len(stddevs) == 1 else None,
        )

    @property
    def any(self) -> bool:
        """Whether some observer's filter reaches beyond its pixel."""
        return bool(self.wide)

    @property
    def taps(self) -> int:
        """Pixels per axis that a splat may reach: ceil(2 r)."""
        return math.ceil(2.0 * self.reach)


class LaneFilter:
    """The pixel filter of each lane's observer (not box: lanes of box observers
    get values that their callers select away)."""

    def __init__(self, kinds: FilterKinds, code: mi.UInt32, stddev: mi.Float | float):
        self.kinds = kinds
        self.fid = code & 3 if len(kinds.wide) > 1 else next(iter(kinds.wide))
        self.cut = (code & CUT) != 0 if kinds.cut else False
        self.stddev = stddev

    def _pick(self, per_kind: dict[int, Callable]):
        """The value of the lane's filter, computed for the filters present only."""
        kinds = sorted(self.kinds.wide)
        out = per_kind[kinds[-1]]()
        for k in kinds[:-1]:
            out = dr.select(self.fid == k, per_kind[k](), out)
        return out

    # -- film points ---------------------------------------------------------
    def offset(self, u: mi.Point2f, edge: tuple[mi.Bool, mi.Bool]) -> mi.Point2f:
        """Film point relative to the pixel's corner from a canonical sample: u
        (uniform on the square), or c + d with d from p1 along an axis where
        the pixel is in the film's first or last column (row)."""
        s = self.stddev
        drawn = self._pick(
            {
                TENT: lambda: 0.5 + mi.warp.square_to_tent(u),
                GAUSSIAN: lambda: 0.5 + s * math.sqrt(2.0) * dr.erfinv((2.0 * u - 1.0) * _E),
            }
        )
        return mi.Point2f(dr.select(edge[0], drawn.x, u.x), dr.select(edge[1], drawn.y, u.y))

    def margin(self) -> mi.Float | float:
        """How far beyond the film's edge native film points reach (pixels).  Without
        sample_border too: they are traced and shared, though their own pixels
        take nothing from beyond the edge (the multi-view weights count them)."""
        s = self.stddev
        return self._pick({TENT: lambda: 0.5, GAUSSIAN: lambda: 4.0 * s - 0.5})

    # -- densities and weights -------------------------------------------------
    def _density(self, d: mi.Float) -> mi.Float:
        """p1(d)."""
        s = self.stddev
        return self._pick(
            {
                TENT: lambda: dr.maximum(1.0 - dr.abs(d), 0.0),
                GAUSSIAN: lambda: dr.select(
                    dr.abs(d) < 4.0 * s, dr.exp(-0.5 * dr.square(d / s)) / (s * _MASS), 0.0
                ),
            }
        )

    def _weight(self, d: mi.Float) -> mi.Float:
        """f1(d)."""
        s = self.stddev
        return self._pick(
            {
                TENT: lambda: dr.maximum(1.0 - dr.abs(d), 0.0),
                GAUSSIAN: lambda: (
                    dr.maximum(dr.exp(-0.5 * dr.square(d / s)) - _BIAS, 0.0) / (s * _AREA)
                ),
            }
        )

    def _cdf(self, t: mi.Float) -> mi.Float:
        """int_{-inf}^t f1."""
        s = self.stddev

        def tent():
            t1 = dr.clip(t, -1.0, 1.0)
            return dr.select(t1 < 0.0, 0.5 * dr.square(1.0 + t1), 1.0 - 0.5 * dr.square(1.0 - t1))

        def gaussian():
            t1 = dr.clip(t, -4.0 * s, 4.0 * s)
            e = dr.erf(t1 / (s * math.sqrt(2.0)))
            return (math.sqrt(0.5 * math.pi) * (e + _E) - _BIAS * (t1 / s + 4.0)) / _AREA

        return self._pick({TENT: tent, GAUSSIAN: gaussian})

    def first_tap(self, x: mi.Float) -> mi.Int32:
        """The first of the :attr:`FilterKinds.taps` pixels (along one axis) whose
        centres may lie within the radius of x."""
        return mi.Int32(dr.floor(x - (0.5 + self.kinds.reach))) + 1

    def _taps(self, x: mi.Float) -> list[mi.Int32]:
        first = self.first_tap(x)
        return [first + i for i in range(self.kinds.taps)]

    def cover1(self, x: mi.Float, size: mi.Float) -> mi.Float:
        """cover1(x): the density of native film points along one axis, per sample
        per pixel: p1 about the first and last pixel's centres, 1 on the others."""
        interior = (x >= 1.0) & (x < size - 1.0)
        out = dr.select(interior, 1.0, 0.0)
        out += self._density(x - 0.5)
        out += dr.select(size > 1.0, self._density(x - (size - 0.5)), 0.0)
        return out

    def tap_weight(self, x: mi.Float, q: mi.Int32, size: mi.UInt32) -> mi.Float:
        """f1(x - c_q) along one axis (q may lie off the film: the caller masks
        it); without sample_border, f1 / N1(q), renormalised over the film."""
        c = mi.Float(q) + 0.5
        w = self._weight(x - c)
        if self.kinds.cut:
            share = self._cdf(mi.Float(size) - c) - self._cdf(-c)
            w = dr.select(self.cut, w / dr.maximum(share, 1e-30), w)
        return w

    def footprint(self, x: mi.Float, size: mi.UInt32) -> list[tuple[mi.Int32, mi.Float]]:
        """(q, :meth:`tap_weight`) for the pixels q along one axis a splat at x may reach."""
        return [(q, self.tap_weight(x, q, size)) for q in self._taps(x)]
