"""The one path-extension loop of mvpt (unidirectional path tracing).

Both methods continue paths with :func:`trace_path`: the independent method
from the camera ray, the multi-view method from the bounce it sampled at the
shared vertex y.  The loop is Mitsuba's ``path`` integrator written against
Dr.Jit (compare ``mitsuba/python/ad/integrators/prb.py``):

* emission hit by a BSDF-sampled ray, weighted against light sampling with the
  power heuristic  w_bsdf = p_bsdf^2 / (p_bsdf^2 + p_light^2);
* next-event estimation at each vertex, weighted w_light = p_light^2 / (p_light^2 + p_bsdf^2);
* BSDF sampling for the next direction;
* Russian roulette from ``rr_depth`` on with q = min(max(beta) * eta^2, 0.95);
* ``max_depth`` counts path segments from the camera (Mitsuba's convention):
  a vertex at depth d does NEE and continues only while d + 1 < max_depth.

The multi-view method feeds the mixture pdf of its shared bounce in as
``prev_pdf``; any pair of weights that sums to one keeps the estimate unbiased.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi

from .sobol import VertexSamples


@dataclass(frozen=True)
class PathSettings:
    max_depth: int = 8
    rr_depth: int = 5
    #: A deliberately broken estimator, for tests that must fail on it:
    #: "no-light-mis" (light samples unweighted) or "no-bsdf-mis" (emission hit
    #: by BSDF samples unweighted).  None in every real render.
    broken: str | None = None


def power_heuristic(pdf_a, pdf_b):
    """Power heuristic (beta = 2) pdf_a^2 / (pdf_a^2 + pdf_b^2), 0 where undefined."""
    a2, b2 = pdf_a * pdf_a, pdf_b * pdf_b
    w = a2 / (a2 + b2)
    return dr.select(dr.isfinite(w), w, 0.0)


@dr.syntax
def trace_path(
    scene: mi.Scene,
    sampler: mi.Sampler,
    ray: mi.Ray3f,
    settings: PathSettings,
    active: mi.Bool,
    depth: mi.UInt32 | None = None,
    prev_si: mi.SurfaceInteraction3f | None = None,
    prev_pdf: mi.Float | None = None,
    prev_delta: mi.Bool | None = None,
    first_vertex: VertexSamples | None = None,
    first_emission: mi.Float | None = None,
) -> mi.Spectrum:
    """Radiance arriving along ``ray`` (towards its origin), by path tracing.

    ``depth`` is the depth of the first vertex to be found (0 for a camera
    ray).  ``prev_si``/``prev_pdf``/``prev_delta`` describe how ``ray`` was
    sampled, for the MIS weight of the emission it hits: a camera ray has
    ``prev_delta = True`` (weight 1); a bounce sampled with pdf p at vertex x
    has ``prev_si = x, prev_pdf = p, prev_delta = False``.

    ``first_vertex``: the light, bounce and lobe samples of the vertex at
    depth 0 (the camera ray's hit; mvpt.integrators.sobol) in place of the
    sampler's, which are drawn all the same (every vertex keeps its dimensions).

    ``first_emission``: per lane, the weight of a camera ray's own hit's
    emission (depth 0): 0 where the emission seen directly is estimated on its
    own there (:mod:`mvpt.integrators.seen_emission`); None: 1.
    """
    bsdf_ctx = mi.BSDFContext()
    ray = mi.Ray3f(ray)
    active = mi.Bool(active)
    depth = mi.UInt32(0) if depth is None else mi.UInt32(depth)
    L = mi.Spectrum(0.0)
    beta = mi.Spectrum(1.0)
    eta = mi.Float(1.0)
    prev_si = dr.zeros(mi.SurfaceInteraction3f) if prev_si is None else prev_si
    prev_pdf = mi.Float(1.0) if prev_pdf is None else mi.Float(prev_pdf)
    prev_delta = mi.Bool(True) if prev_delta is None else mi.Bool(prev_delta)
    max_depth = settings.max_depth
    rr_depth = settings.rr_depth
    mis_light = settings.broken != "no-light-mis"
    mis_bsdf = settings.broken != "no-bsdf-mis"
    given = first_vertex is not None

    while dr.hint(active, max_iterations=-1, label="mvpt path"):
        si = scene.ray_intersect(ray, mi.RayFlags.All, coherent=depth == 0, active=active)

        # Emission hit by this ray, weighted against light sampling at prev_si.
        ds = mi.DirectionSample3f(scene, si=si, ref=prev_si)
        p_light = scene.pdf_emitter_direction(prev_si, ds, ~prev_delta)
        w_bsdf = dr.select(prev_delta | (not mis_bsdf), 1.0, power_heuristic(prev_pdf, p_light))
        if first_emission is not None:
            w_bsdf = dr.select(depth == 0, first_emission, w_bsdf)
        L += beta * w_bsdf * ds.emitter.eval(si, active)

        active_next = active & si.is_valid() & (depth + 1 < max_depth)
        bsdf = si.bsdf(ray)

        # Next-event estimation.
        active_em = active_next & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
        # One light sample; em_weight = Le G / p_light, 0 if occluded.
        u_light = sampler.next_2d()
        if given:
            u_light = dr.select(depth == 0, first_vertex.light, u_light)
        ds, em_weight = scene.sample_emitter_direction(si, u_light, True, active_em)
        active_em &= ds.pdf != 0.0
        wo = si.to_local(ds.d)
        f_em, pdf_em = bsdf.eval_pdf(bsdf_ctx, si, wo, active_em)
        w_light = dr.select(ds.delta, 1.0, power_heuristic(ds.pdf, pdf_em)) if mis_light else 1.0
        L += dr.select(active_em, beta * w_light * f_em * em_weight, 0.0)

        # BSDF sampling of the next direction.
        u_lobe, u_bounce = sampler.next_1d(), sampler.next_2d()
        if given:
            u_lobe = dr.select(depth == 0, first_vertex.lobe, u_lobe)
            u_bounce = dr.select(depth == 0, first_vertex.bounce, u_bounce)
        bs, bsdf_weight = bsdf.sample(bsdf_ctx, si, u_lobe, u_bounce, active_next)
        ray = si.spawn_ray(si.to_world(bs.wo))
        eta *= bs.eta
        beta *= bsdf_weight
        prev_si = dr.detach(si, True)
        prev_pdf = bs.pdf
        prev_delta = mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)

        # Russian roulette.
        beta_max = dr.max(beta)
        active_next &= beta_max != 0.0
        rr_prob = dr.minimum(beta_max * eta * eta, 0.95)
        rr_active = depth >= rr_depth
        beta[rr_active] *= dr.rcp(rr_prob)
        active_next &= ~rr_active | (sampler.next_1d() < rr_prob)

        depth[si.is_valid()] += 1
        active = active_next

    return L
