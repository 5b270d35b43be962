"""The multi-view method in one kernel per chunk, for rigs of a few observers.

The steps of :mod:`mvpt.integrators.estimator`, scheduled on the chunk's P
prefix lanes only: each prefix handles its M members one after another in
straight-line code (a Python loop over the member slots, unrolled when the
kernel is traced), so nothing is stored between the steps and the whole
chunk is one kernel, as in the independent method.  The staged layout
(:mod:`mvpt.integrators.multiview`) keeps every step's results in arrays and
launches a dozen kernels per chunk; on small rigs that bookkeeping is most of
what sharing costs.  The unrolled code grows with M (the denominators with
M^2 where a selection is on), so the staged layout takes over above
``MultiviewSettings.fused_max_members`` observers.

Per prefix p (native observer l, hit y) and member slot i (observer k_i):

    shift:        x_i, g_i, candidate_i          (mvpt.sharing.shift.shift_to)
    visibility:   V_i = [shadow ray y -> k_i's near plane is free]
    roulette:     selected_i = [k_i = l] or V_i [xi_i < p_sel(l -> k_i)]
    denominator:  d_i = sum_j D_j g_j p_sel(j -> k_i) [j eligible]
    weight:       w_i = g_i / d_i                 (mvpt.sharing.weights)
    shared vertex: one member m of S drawn uniformly, w_o ~ f_m, pdf = mean_S pdf_k
    splat:        k_i gets w_i (Le_i + f_i(w_L) Le G / p_L w_L + f_i(w_o) L_i / p_mix)

The seconds of a fused chunk are one figure (``seconds_split["fused"]``):
there are no stages to time apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi

from ..arrays import opaque
from ..job import MultiviewSettings
from ..sharing.materials import GLOSSY, MaterialTable
from ..sharing.shift import shift_to
from ..sharing.weights import slot_denominators, technique_density
from . import estimator as est
from .context import Chunk, RenderContext
from .timing import closed_per_lane, splats_per_lane

#: With a selection roulette on (Jacobian, or material in a scene with glossy
#: lobes) the denominators are O(M^2) unrolled terms: fused up to this many
#: members only, to keep the kernel's size and compile time in bounds.
PAIRWISE_MAX_MEMBERS = 9


def fits(options: MultiviewSettings, materials: MaterialTable, members: int) -> bool:
    """Whether a chunk shared among ``members`` observers runs fused."""
    limit = options.fused_max_members
    if options.jacobian_selection or (options.material_selection and materials.has_glossy):
        limit = min(limit, PAIRWISE_MAX_MEMBERS)
    return members <= limit


def render_chunk(ctx: RenderContext, chunk: Chunk) -> None:
    """Trace one chunk of shared paths and splat every contribution, in one
    kernel (arguments as :func:`mvpt.integrators.multiview.render_chunk`);
    its counters read back after it."""
    stats, film, samples, step = ctx.stats, chunk.film, chunk.samples, chunk.step
    timer = est.Timer(stats)
    counts = ctx.launch(trace_chunk, ctx, chunk)
    timer.lap("fused", *film.arrays, *counts)
    passed, seen, kept, splats, outside, Q = (int(c[0]) for c in counts[:6])
    shareable = counts[6] if step is not None else None
    M, P = chunk.members.count, samples.count
    est.count_stats(stats, step, samples, P, M, Q, shareable, passed, seen, kept, splats, outside)


def trace_chunk(ctx: RenderContext, chunk: Chunk) -> tuple:
    """The chunk's kernel (no host reads: mvpt.integrators.frozen); returns the
    totals (passed, visible, kept, splats, outside, shareable prefixes) and,
    in motion passes, the shareable mask."""
    scene, path, materials = ctx.scene, ctx.path, ctx.materials
    film, samples, step = chunk.film, chunk.samples, chunk.step

    # 1. Prefix: camera ray, hit y, shareable? ------------------------------
    ray, si, mode, alpha, shareable, on_emitter = est.trace_prefix(ctx, chunk)

    # 2.-4. Shift, visibility, selection, weights (one member slot after another)
    sl = _slots(ctx, chunk, si, mode, alpha, shareable)

    # 5. Shared vertex and the suffix ----------------------------------------
    v, p_mix, light = _shared_vertex(ctx, chunk, sl, si, shareable)
    # Unshared prefixes take their first vertex's own samples.
    first_vertex = samples.vertex()
    L_i = est.continue_path(
        scene, chunk.sampler, path, ray, si, shareable, v.bs.wo, p_mix, first_vertex
    )

    # 6. Splat: unshared prefixes into their own pixel, shared ones into S --
    est.splat_native(film, step, samples, L_i, ~shareable)
    free = est.view_free_radiance(v, light, p_mix, L_i)
    shared = est.SharedSplat(est.Lanes(), v, p_mix, light, free, L_i, on_emitter)
    for k, sh, s, w in zip(sl.ks, sl.shifts, sl.selected, sl.weight, strict=True):
        est.splat_member(scene, path, materials, film, step, k, sh, s, w, shared)

    # Statistics, counted per prefix in the same kernel.
    counts = [mi.UInt32(0) for _ in range(5)]
    for k, o, vis, native, s in zip(sl.ks, sl.other, sl.vis, sl.native, sl.selected, strict=True):
        counts[0] += mi.UInt32(o)
        counts[1] += mi.UInt32(vis & ~native)
        counts[2] += mi.UInt32(s & ~native)
        counts[3] += splats_per_lane(step, k, s)
        if step is not None:
            counts[4] += closed_per_lane(step, k, s)
    # The counters with the splats (sums of unevaluated counters would be
    # kernels of their own, computing them again).
    chunk.evaluate(shareable, *counts)
    totals = [dr.sum(c) for c in counts] + [mi.UInt32(dr.count(shareable))]
    return (*totals, shareable) if step is not None else tuple(totals)


@dataclass
class _Slots:
    """What steps 2-4 leave per member slot i (one list entry per slot)."""

    ks: list  # observer k_i
    shifts: list  # the shift to k_i
    native: list  # k_i = l
    other: list  # k_i != l passed the cheap tests
    vis: list  # V_i
    selected: list  # k_i in S
    weight: list  # w_i


def _slots(ctx: RenderContext, chunk: Chunk, si, mode, alpha, shareable) -> _Slots:
    """Steps 2-4 for every member slot, unrolled: shift, cheap tests,
    visibility, D_i, the roulette and the MIS weights."""
    options, materials, samples = ctx.options, ctx.materials, chunk.samples
    use_material = options.material_selection and materials.has_glossy
    lanes = est.Lanes()  # every value is the lane's own prefix's
    # (Opaque: one kernel for every member set of M observers, not one per set.)
    ks = [dr.opaque(mi.UInt32, k) for k in chunk.members.ids]
    l, film_l, lens = samples.observer, samples.film, samples.lens
    shifts = [shift_to(ctx.cameras, si, l, film_l, lens, k, None) for k in ks]
    film, density_map, step = chunk.film, chunk.density_map, chunk.step
    native, candidate, other, vis, density = [], [], [], [], []
    glossy, rho_peak = [], []
    for k, sh in zip(ks, shifts, strict=True):
        native.append(shareable & sh.native)
        candidate.append(shareable & sh.candidate)
        v, o = est.visibility(ctx.scene, sh, native[-1], candidate[-1])
        vis.append(v)
        other.append(o)
        density.append(
            est.member_density(film, density_map, step, k, sh, lanes, samples.density, o)
        )
        if use_material:
            glossy.append(candidate[-1] & (mode >= GLOSSY))
            rho_peak.append(est.peak_pdf(sh, glossy[-1]))

    # 3. Selection: one roulette per member on p_sel(l -> k_i).
    g_l = _native_value(native, [sh.g for sh in shifts], mi.Float(0.0))
    wi_l = _native_value(native, [sh.si.wi for sh in shifts], mi.Vector3f(si.wi))
    g_l = g_l if options.jacobian_selection else None
    wi_l = wi_l if use_material else None
    # (The width of the lanes' arrays, not samples.count: a frozen launch
    # replays for any width, mvpt.integrators.frozen.)
    P = dr.width(samples.observer)
    rng = mi.PCG32(
        size=P,
        initstate=opaque(mi.UInt64, chunk.seed),
        initseq=mi.UInt64(dr.arange(mi.UInt32, P)),
    )
    selected = []
    for i, sh in enumerate(shifts):
        g_i, rho_i = (glossy[i], rho_peak[i]) if use_material else (None, None)
        u = rng.next_float32()
        selected.append(est.roulette(sh, native[i], vis[i], u, g_l, wi_l, g_i, rho_i, mode, alpha))

    # 4. MIS weights w_i = g_i / sum_j D_j g_j p_sel(j -> k_i) [j eligible].
    a = [
        technique_density(est.eligible_observers(options, v, c, s), d, sh.g)
        for v, c, s, d, sh in zip(vis, candidate, selected, density, shifts, strict=True)
    ]
    denoms = slot_denominators(
        a, shifts, rho_peak, mode, alpha, options.jacobian_selection, use_material
    )
    weight = [est.mis_weight(s, sh.g, d) for s, sh, d in zip(selected, shifts, denoms, strict=True)]
    return _Slots(ks, shifts, native, other, vis, selected, weight)


def _shared_vertex(ctx: RenderContext, chunk: Chunk, sl: _Slots, si, shareable):
    """Step 5 per prefix: the member choice, the mixture bounce, the shared
    light sample; returns (vertex, p_mix, Le G / p_L w_L)."""
    u_member, u_lobe, u_bounce, u_light = est.vertex_samples_of(
        chunk.sampler, chunk.samples, None, chunk.patterns
    )
    # The floor(u n_S)-th selected member's view direction.
    n_sel = mi.UInt32(0)
    for s in sl.selected:
        n_sel += mi.UInt32(s)
    pick = dr.minimum(mi.UInt32(u_member * mi.Float(n_sel)), dr.maximum(n_sel, 1) - 1)
    wi_m, seen = mi.Vector3f(si.wi), mi.UInt32(0)
    for s, sh in zip(sl.selected, sl.shifts, strict=True):
        wi_m = dr.select(s & (seen == pick), sh.si.wi, wi_m)
        seen += mi.UInt32(s)
    v = est.sample_shared_vertex(
        ctx.scene, ctx.path, ctx.materials, si, wi_m, shareable, u_lobe, u_bounce, u_light
    )
    sum_bounce, sum_light = mi.Float(0.0), mi.Float(0.0)
    for s, sh in zip(sl.selected, sl.shifts, strict=True):
        pdf, pdf_light = est.member_pdfs(v, si, sh.si.wi, s)
        sum_bounce += pdf
        sum_light += pdf_light
    p_mix, light = est.mixture(v, shareable, sum_bounce, sum_light, n_sel)
    return v, p_mix, light


def _native_value(native: list, values: list, default):
    """The value of the member slot that is the prefix's own observer l."""
    out = default
    for is_native, v in zip(native, values, strict=True):
        out = dr.select(is_native, v, out)
    return out
