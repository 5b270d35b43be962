"""One sample pattern per pass for the shared vertex, common to every pixel of the rig.

The shared vertex y of a path draws two 2D samples: the bounce and the light
sample.  A pixel q of view k sums its own native samples and the samples of
the other views that land in q.  With a per-pixel stratified sampler the
first set is stratified and the second is not: the samples of view j that
land in q come from two to four pixels of j, parts of their patterns cut by
film position, and that second half of the estimate is nearly plain Monte
Carlo.

Here the two 2D samples of native sample j (of n this pass) of view k are

    u = S(k n + pi_k(j)) XOR s,

S the 2D Sobol (0, 2)-sequence, pi_k a random permutation of [0, n) per
(pass, dimension, view) and s a random 32-bit pair per (pass, dimension)
(:func:`~mvpt.integrators.wavefront.stratified_offsets`).  Every pixel of a
view uses the same points, so the samples of view j that land in pixel q of
view k, whose film points are the pieces of j's one film pattern
(``film_strata = "shared"``) that a locally constant shift puts into q, are
all n of j's points, once each; and the K views take the K consecutive
segments of one sequence: what q receives from all of them is the first K n
points of S, a (0, m, 2)-net when K n = 2^m.

Unbiased: s is uniform and independent of everything else, so every u is
uniform, and the two dimensions (their own s) and the film point (its own
shift) are independent of each other: each path is distributed as with
independent samples, and the estimator's expectation is unchanged.

The cost is correlation between pixels: the same points in every pixel of a
pass make neighbouring pixels err alike.  The error is lower per pixel and
higher over blocks of pixels, so it is off by default
(``view_patterns = true`` turns it on; docs/derivations.md, "One sample
pattern per pass").
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi

from .wavefront import chunk_seed, stratified_offsets

#: The shared vertex's two 2D samples.
BOUNCE = 1
LIGHT = 2

#: A deliberately broken pattern for the test that must fail on it: the same
#: shift s in every render (then the points are not uniform over the renders).
BROKEN_SHIFT = False


@dataclass(frozen=True)
class ViewPatterns:
    """The patterns of one uniform pass: ``spp`` samples in every pixel of ``views`` views."""

    seed: int  # of this pass (render seed, pass index)
    spp: int
    views: int

    def point(self, dim: int, observer: mi.UInt32, sample: mi.UInt32) -> mi.Point2f:
        """Sample ``dim`` of native sample ``sample`` (0 <= sample < spp) of ``observer``."""
        n = self.spp
        # pi_k(j): a Kensler permutation of [0, n) seeded per (pass, dim, view),
        # so that the film point and the two samples are paired at random.
        perm_seed = dr.opaque(mi.UInt32, chunk_seed(self.seed, dim, 1)) + observer * 0x9E3779B1
        j = mi.permute_kensler(sample, n, perm_seed)
        index = observer * dr.opaque(mi.UInt32, n) + j
        shift_seed = 0x5EED if BROKEN_SHIFT else chunk_seed(self.seed, dim, 2)
        bits = max(1, (self.views * n - 1).bit_length())
        return stratified_offsets(
            mi.UInt32(0), mi.UInt32(dim), index, shift_seed, per_pixel=False, bits=bits
        )
