"""The Sobol sequence, randomised, for the film points and the first vertex.

A pixel's native samples are numbered along one sequence over all the passes
of a render (index i = the samples it already has + j).  Sample i takes

* its film point from Sobol dimensions 0 and 1, digitally shifted (XOR) per
  observer or per pixel (:func:`~mvpt.integrators.wavefront.stratified_offsets`);
* the light sample, the bounce sample and the lobe choice of its first
  vertex (the camera ray's hit, the multi-view method's shared vertex y),
  and there the multi-view method's choice of a member's lobe, from
  dimensions ``LIGHT_DIMS``, ``BOUNCE_DIMS``, ``LOBE_DIM`` and ``MEMBER_DIM``
  of the same point i, Owen-scrambled per pixel (:func:`vertex_samples`).

Because the film point and the vertex samples come from one point of one
sequence, a pixel's samples are stratified jointly: those whose film point
lies in a part of the pixel are themselves well spread over the light and
the BSDF lobe.  That is what the multi-view method needs.  The samples that
view j shifts into pixel q of view k are the parts of two to four pixels of
j that the shift cuts out by film position.  With a sampler that pairs
dimensions at random (multijitter: an independent permutation per
dimension) each part is a random subset of its pixel's strata, and half of
q's estimate is nearly plain Monte Carlo.  The independent method gains
from the same samples, and uses them too.

Unbiased: each scrambled coordinate is finally XORed with a uniform random
32-bit value of its own (per pixel, per dimension), so every single sample's
coordinates are uniform and independent of each other and of the film
point's shift; the samples of one pixel are dependent (that is the
stratification), which leaves the expectation of their sum unchanged.
Pixels are scrambled independently, so their errors are not correlated.

Direction numbers: Joe and Kuo's (new-joe-kuo-6.21201) for dimensions 1-7,
dimension 0 being van der Corput's radical inverse (bit reversal).
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi

from ..arrays import opaque

#: (degree s, coefficients a, initial m_1..m_s) of Sobol dimensions 1..7
#: (Joe and Kuo's d = 2..8: primitive polynomials x+1, x^2+x+1, x^3+x+1,
#: x^3+x^2+1, x^4+x+1, x^4+x^3+1, x^5+x^2+1).
JOE_KUO = (
    (1, 0, (1,)),
    (2, 1, (1, 3)),
    (3, 1, (1, 3, 1)),
    (3, 2, (1, 1, 1)),
    (4, 1, (1, 1, 3, 3)),
    (4, 4, (1, 3, 5, 13)),
    (5, 2, (1, 1, 5, 5, 17)),
)

#: The first vertex's samples: dimensions of the film point's Sobol point.
#: The light pair (4, 6) is a (0, m, 2)-net for the first 4 to 16 points, so a
#: pixel's first few light samples (and the few extra paths of
#: mvpt.integrators.unshared) are stratified too (docs/derivations.md).
LIGHT_DIMS = (4, 6)
BOUNCE_DIMS = (2, 3)
LOBE_DIM = 5  # the BSDF's lobe choice
MEMBER_DIM = 7  # the multi-view method's choice of the member whose lobe is sampled


def _directions(s: int, a: int, m: tuple[int, ...]) -> tuple[int, ...]:
    """The 32 direction numbers v_k = m_k 2^(32-k) (k = 1..32) of one dimension:
    m_k = 2 a_1 m_(k-1) ^ 4 a_2 m_(k-2) ^ ... ^ 2^s m_(k-s) ^ m_(k-s)
    (Bratley and Fox), a_i the bits of ``a`` from the highest."""
    m = list(m)
    for k in range(s, 32):
        new = m[k - s] ^ (m[k - s] << s)
        for i in range(1, s):
            if (a >> (s - 1 - i)) & 1:
                new ^= m[k - i] << i
        m.append(new)
    return tuple(m[k] << (31 - k) for k in range(32))


#: DIRECTIONS[d][b]: the 32-bit column b of dimension d's generator matrix.
DIRECTIONS = (tuple(1 << (31 - b) for b in range(32)),) + tuple(_directions(*d) for d in JOE_KUO)


def index_bits(bits: int) -> int:
    """The bit count a Sobol loop runs over for indices below 2^bits: 16, 24
    or 32 (a new count is a new kernel: one for every render under 65536
    samples per pixel, not one more when a render passes 256)."""
    return min(32, 8 * max(2, -(-bits // 8)))


def sobol(index: mi.UInt32, dim: int, bits: int = 32) -> mi.UInt32:
    """Coordinate ``dim`` of Sobol point ``index`` as a 32-bit fraction
    (the XOR of the direction numbers of index's set bits); every index must
    be below 2^bits."""
    if dim == 0:
        return dr.brev(index)
    out = mi.UInt32(0)
    for b, v in enumerate(DIRECTIONS[dim][: index_bits(bits)]):
        out ^= dr.select((index & (1 << b)) != 0, mi.UInt32(v), mi.UInt32(0))
    return out


def owen_scramble(x: mi.UInt32, seed: mi.UInt32) -> mi.UInt32:
    """A nested uniform (Owen) scramble of the 32-bit fraction x, hashed
    (Burley, "Practical hash-based Owen scrambling", JCGT 2020): in the
    bit-reversed word each step changes a bit only as a function of the bits
    below it, i.e. each digit of x is permuted as a function of the digits
    before it, so a (t, m, s)-net stays one."""
    x = dr.brev(x)
    x ^= x * 0x3D20ADEA
    x += seed
    x *= (seed >> 16) | 1
    x ^= x * 0x05526C56
    x ^= x * 0x53A22864
    return dr.brev(x)


def unit_float(x: mi.UInt32) -> mi.Float:
    """The top 24 bits of a 32-bit fraction as a float in [0, 1) (exact)."""
    return mi.Float(x >> 8) * 2.0**-24


#: A deliberately broken scramble for the test that must fail on it: the
#: same scramble in every pixel and render (then the samples are not uniform).
BROKEN_SCRAMBLE = False


@dataclass
class VertexSamples:
    """The samples of a path's first vertex (the camera ray's hit)."""

    light: mi.Point2f
    bounce: mi.Point2f
    lobe: mi.Float
    member: mi.Float


def vertex_samples(pixel: mi.UInt32, index: mi.UInt32, seed, bits: int) -> VertexSamples:
    """The first vertex's samples of sample ``index`` of global pixel ``pixel``
    in the sequence seeded by ``seed``: Sobol dimensions ``LIGHT_DIMS``,
    ``BOUNCE_DIMS``, ``LOBE_DIM`` and ``MEMBER_DIM``, each Owen-scrambled and
    then XOR-shifted by random 32-bit values of its pixel."""
    state = 0x5EED if BROKEN_SCRAMBLE else seed
    rng = mi.PCG32(
        size=1,
        initstate=opaque(mi.UInt64, state),
        initseq=mi.UInt64(0) if BROKEN_SCRAMBLE else mi.UInt64(pixel),
    )

    def coordinate(d: int) -> mi.Float:
        scramble, shift = rng.next_uint32(), rng.next_uint32()
        return unit_float(owen_scramble(sobol(index, d, bits), scramble) ^ shift)

    light = mi.Point2f(*(coordinate(d) for d in LIGHT_DIMS))
    bounce = mi.Point2f(*(coordinate(d) for d in BOUNCE_DIMS))
    return VertexSamples(light, bounce, coordinate(LOBE_DIM), coordinate(MEMBER_DIM))
