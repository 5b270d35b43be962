"""The multi-view MIS weight (method.md, "Multi-view MIS weight").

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
from .selection import lobe_peak, p_jacobian, p_material


@dr.syntax
def denominators(
    p: mi.UInt32,
    k: mi.UInt32,
    K: int,
    si_k: mi.SurfaceInteraction3f,
    g: mi.Float,
    density: mi.Float,
    wi: mi.Vector3f,
    eligible: mi.Bool,
    rho_peak_k: mi.Float,
    mode: mi.UInt32,
    alpha: mi.Float,
    use_jacobian: bool,
    use_material: bool,
    active: mi.Bool,
) -> mi.Float:
    """sum_j D_j g_j p_sel(j -> k) [j eligible] for every active pair lane (p, k).

    ``g``, ``density`` (D_j at j's pixel), ``wi`` and ``eligible`` are pair-lane
    arrays (index p * K + j);
    ``eligible`` is "j could have produced this prefix" (or its approximation).
    A symbolic loop over j: one compiled kernel, no Python loop per observer.
    """
    bsdf_ctx = mi.BSDFContext()
    bsdf = si_k.bsdf()
    g_k = dr.gather(mi.Float, g, p * K + k, active)
    total = mi.Float(0.0)
    j = mi.UInt32(0)
    while dr.hint(j < K, label="mvpt denominator"):
        e_j = p * K + j
        ok = active & dr.gather(mi.Bool, eligible, e_j, active)
        g_j = dr.gather(mi.Float, g, e_j, ok)
        d_j = dr.gather(mi.Float, density, e_j, ok)
        p_sel = mi.Float(1.0)
        if use_jacobian:
            p_sel *= p_jacobian(g_j, g_k)
        if use_material:
            glossy = ok & (mode >= 2) & (j != k)
            w_j = lobe_peak(dr.gather(mi.Vector3f, wi, e_j, glossy))
            rho = bsdf.pdf(bsdf_ctx, si_k, w_j, glossy)
            p_sel *= p_material(rho, rho_peak_k, alpha, mode)
        p_sel = dr.select(j == k, 1.0, p_sel)
        total += dr.select(ok, d_j * g_j * p_sel, 0.0)
        j += 1
    return total
