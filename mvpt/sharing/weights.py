"""The multi-view MIS weight: its denominators, on pair lanes or per member slot
(the fused layout sums :func:`term` over its slots, mvpt.integrators.fused).

Every observer j is a sampling technique with native density D_j per unit of
film area, lens sample and time (relative units: 1 for uniform spp).  In the
common measure "hits per unit area at y" its density is D_j g_j, with
g_j = |d x_j / d A_y| (:func:`mvpt.camera.CameraArray.film_density`).  A
sample of j reaches k's film with probability p_sel(j -> k) V_j, so the
multi-sample balance heuristic gives, for every contribution to observer k,

    value = f_k * g_k / sum_j [ D_j g_j p_sel(j -> k) V_j ]       (p_sel(k -> k) = 1)

where f_k is k's integrand in its own film/lens measure (the radiance towards
k's lens point, the sensors' importance being 1 there).  The sum runs over
every observer that could have produced the prefix (passed the cheap tests and
sees y), not only those the roulette kept: that is what makes it unbiased.

``mode`` selects the study variants whose bias the benchmarks measure:

* ``"unbiased"``: the formula above.
* ``"paper"``: eq. 19 with the normalisation constant cancelled, i.e. the
  visibility of the other observers left out of the denominator (it sums over
  every j that passed the cheap tests).
* ``"selected"``: the sum only over the observers the roulette selected (the
  first author's teaching code); the weights then depend on the roulette.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi

from ..job import WEIGHT_MODES  # noqa: F401  (re-exported: the modes documented above)
from .materials import GLOSSY
from .pairs import PairLanes
from .selection import p_select


def technique_density(eligible, density, g) -> mi.Float:
    """a_j = D_j g_j [j eligible]: technique j's density in the measure "hits
    per unit area at y", 0 where j does not enter the denominators."""
    return dr.select(eligible, density * g, 0.0)


def denominators(
    pairs: PairLanes,
    si: mi.SurfaceInteraction3f,
    a: mi.Float,
    g: mi.Float,
    wi: mi.Vector3f,
    rho_peak_k: mi.Float,
    mode: mi.UInt32,
    alpha: mi.Float,
    use_jacobian: bool,
    use_material: bool,
    active: mi.Bool,
) -> mi.Float:
    """sum_j D_j g_j p_sel(j -> k) [j eligible] for every active pair lane (p, k).

    ``si`` is the prefixes' hit (P lanes); ``a`` (:func:`technique_density`),
    ``g`` and ``wi`` (the local direction towards j at y) are pair-lane
    arrays over the members j of each prefix (:mod:`mvpt.sharing.pairs`; the
    members without a lane fail the cheap tests: their terms are 0).

    Where every p_sel(j -> k) is 1 (no Jacobian selection, and a diffuse y or
    no material selection) the sum is the same for every k of a prefix: one
    sum over its pair lanes, O(M).  Otherwise it is a symbolic loop
    over j, O(M^2), run on the lanes that need it only (compacted).
    """
    if use_jacobian:
        # Every active lane takes the pairwise loop: no separable sum needed.
        total = dr.zeros(mi.Float, dr.width(a))
    else:
        (sums,) = pairs.member_sums(a)
        total = dr.gather(mi.Float, sums, pairs.p)
        if not use_material:
            return total
    # (A new mask: `&=` would change the caller's `active` in place.)
    pairwise = active if use_jacobian else active & (mode >= GLOSSY)
    lanes = dr.compress(pairwise)
    if dr.width(lanes) == 0:
        return total
    p = dr.gather(mi.UInt32, pairs.p, lanes)
    si_k = None
    if use_material:
        # Gathered from the P prefix lanes (a gather from the pair-lane view
        # would first materialise every field of it, one kernel each).
        si_k = dr.gather(mi.SurfaceInteraction3f, si, p)
        si_k.wi = dr.gather(mi.Vector3f, wi, lanes)
    loop_total = _pairwise_sums(
        pairs,
        p,
        lanes,
        si_k,
        g,
        a,
        wi,
        dr.gather(mi.Float, g, lanes),
        dr.gather(mi.Float, rho_peak_k, lanes) if use_material else None,
        dr.gather(mi.UInt32, mode, lanes),
        dr.gather(mi.Float, alpha, lanes),
        use_jacobian,
        use_material,
    )
    dr.scatter(total, loop_total, lanes)
    return total


@dr.syntax
def _pairwise_sums(
    pairs, p, own, si_k, g, a, wi, g_k, rho_peak_k, mode, alpha, use_jacobian, use_material
):
    """sum_j a_j p_sel(j -> k), a_j = D_j g_j [j eligible], by a symbolic loop over
    the members j of prefix p (``own``: k's lane): one compiled kernel, no
    Python loop per observer."""
    bsdf = si_k.bsdf() if use_material else None
    total = mi.Float(0.0)
    first = dr.gather(mi.UInt32, pairs.offset, p)
    n = dr.gather(mi.UInt32, pairs.count, p)
    j = mi.UInt32(0)
    while dr.hint(j < n, label="mvpt denominator"):
        e_j = first + j
        same = e_j == own
        a_j = dr.gather(mi.Float, a, e_j)
        needed = a_j > 0
        glossy = needed & (mode >= GLOSSY) & ~same if use_material else None
        g_j = dr.gather(mi.Float, g, e_j, needed) if use_jacobian else None
        wi_j = dr.gather(mi.Vector3f, wi, e_j, glossy) if use_material else None
        total += term(a_j, same, g_j, wi_j, glossy, g_k, si_k, bsdf, rho_peak_k, mode, alpha)
        j += 1
    return total


def term(a_j, same, g_j, wi_j, glossy, g_k, si_k, bsdf, rho_peak_k, mode, alpha) -> mi.Float:
    """Observer j's term a_j p_sel(j -> k) of k's denominator, a_j = D_j g_j
    [j eligible]; ``same``: j = k (p_sel = 1).  ``g_j`` is None without the
    Jacobian selection, ``wi_j`` (the local direction towards j, evaluated
    where ``glossy``) None without the material selection."""
    p_sel = p_select(g_j, g_k, wi_j, si_k, bsdf, glossy, rho_peak_k, alpha, mode)
    return dr.select(same, a_j, a_j * p_sel)
