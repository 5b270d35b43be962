"""Selection probabilities: which observers a shared vertex is handed to.

A sample native to observer j is shared with observer k with probability
p_sel(j -> k) = p_jac(j, k) * p_mat(j -> k), decided by one Russian roulette.
Any deterministic function of (y, lens sample, time, j, k) keeps the estimator
unbiased, provided the MIS denominator (:mod:`mvpt.sharing.weights`) uses the
same function; these are the paper's choices.

Jacobian (paper eq. 13): with J = |d x_k / d x_j| = g_k / g_j the change of film
density of the shift,

    p_jac = J if J <= 1 else 1 / J          (symmetric in j and k)

Material (paper eqs. 15-17): rho_k is the BSDF sampling pdf at y for k's view
direction, w_k its peak (the mirror direction of k's view direction), and

    delta(j, k) = 1 - rho_k(w_j) / rho_k(w_k),   p_mat = (1 - delta)^(1 / alpha)

with alpha the GGX/Beckmann roughness at y.  Diffuse lobes: p_mat = 1.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi

from .materials import GLOSSY


def p_jacobian(g_j: mi.Float, g_k: mi.Float) -> mi.Float:
    """min(J, 1/J) for J = g_k / g_j; 0 where either density is 0 or undefined."""
    p = dr.minimum(g_j, g_k) / dr.maximum(g_j, g_k)
    return dr.select(dr.isfinite(p) & (p > 0), p, 0.0)


def lobe_peak(wi: mi.Vector3f) -> mi.Vector3f:
    """Mirror direction of a local view direction about the shading normal (0, 0, 1)."""
    return mi.Vector3f(-wi.x, -wi.y, wi.z)


def p_material(rho_peak_j: mi.Float, rho_peak_k: mi.Float, alpha: mi.Float, mode) -> mi.Float:
    """(rho_k(w_j) / rho_k(w_k))^(1 / alpha) for glossy lobes, 1 for diffuse ones."""
    ratio = dr.clip(rho_peak_j / rho_peak_k, 0.0, 1.0)
    ratio = dr.select(dr.isfinite(ratio), ratio, 0.0)
    p = dr.power(ratio, dr.rcp(dr.maximum(alpha, 1e-4)))
    return dr.select(mode >= GLOSSY, p, 1.0)


def p_select(g_j, g_k, wi_j, si_k, bsdf_k, glossy, rho_peak_k, alpha, mode) -> mi.Float:
    """p_sel(j -> k) = p_jac(g_j, g_k) * p_mat(j -> k), the one function of the
    roulette and of the denominators.  ``g_j`` None: no Jacobian selection;
    ``wi_j`` None: no material selection (else rho_k(w_j) is evaluated with
    ``bsdf_k`` at ``si_k``, wi towards k, where ``glossy``)."""
    p_sel = mi.Float(1.0)
    if g_j is not None:
        p_sel *= p_jacobian(g_j, g_k)
    if wi_j is not None:
        rho = bsdf_k.pdf(mi.BSDFContext(), si_k, lobe_peak(wi_j), glossy)
        p_sel *= p_material(rho, rho_peak_k, alpha, mode)
    return p_sel
