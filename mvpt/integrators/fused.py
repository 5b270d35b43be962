"""The multi-view method in one kernel per chunk, for rigs of a few observers.

The same estimator as :mod:`mvpt.integrators.multiview`, step for step (the
prefix, the shift and its cheap tests, the visibility rays, the roulette, the
unbiased denominators, the mixture bounce, the shared light sample, the
suffix, the splats), but laid out on the chunk's P prefix lanes only: each
prefix handles its M members one after another in straight-line code (a
Python loop over the member slots, unrolled when the kernel is traced), so
nothing is stored between the stages and the whole chunk is one kernel, as
in the independent method.

Why: the staged method keeps every stage's results in arrays (pair lanes,
Q lanes, P lanes) and launches a dozen kernels per chunk.  On a stereo pair
that bookkeeping is most of the cost sharing adds (cornell-box stereo,
256x256, 64 spp, 2 cores: 1.0-1.1 s per render on top of the 3.7-4.0 s the
paths themselves take).  The unrolled code grows with M (the denominators
with M^2 where a selection is on), so the staged method takes over above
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

import drjit as dr
import mitsuba as mi

from ..job import MultiviewSettings
from ..sharing.materials import GLOSSY, MaterialTable
from ..sharing.selection import lobe_peak, p_jacobian, p_material
from ..sharing.shift import shift_to, visible
from ..sharing.weights import term
from .context import Chunk, RenderContext
from .multiview import (
    Timer,
    continue_path,
    count_stats,
    eligible_observers,
    member_pdfs,
    own_lobes,
    trace_prefix,
    vertex_samples_of,
    view_free_radiance,
)
from .pathcore import power_heuristic
from .timing import closed_per_lane, splat, splats_per_lane

#: With a selection roulette on (Jacobian, or material in a scene with glossy
#: lobes) the denominators are O(M^2) unrolled terms: fused up to this many
#: members only (grid:3x3:0.05 with the Jacobian selection: 5600 operations,
#: compiled in 2.3 s once).
PAIRWISE_MAX_MEMBERS = 9


def fits(options: MultiviewSettings, materials: MaterialTable, members: int) -> bool:
    """Whether a chunk shared among ``members`` observers runs fused."""
    limit = options.fused_max_members
    if options.jacobian_selection or (options.material_selection and materials.has_glossy):
        limit = min(limit, PAIRWISE_MAX_MEMBERS)
    return members <= limit


def render_chunk(ctx: RenderContext, chunk: Chunk) -> None:
    """Trace one chunk of shared paths and splat every contribution, in one
    kernel (arguments as :func:`mvpt.integrators.multiview.render_chunk`)."""
    scene, cameras, path, stats = ctx.scene, ctx.cameras, ctx.path, ctx.stats
    options, materials = ctx.options, ctx.materials
    film, sampler, samples, seed = chunk.film, chunk.sampler, chunk.samples, chunk.seed
    members, density_map = chunk.members, chunk.density_map
    step, patterns = chunk.step, chunk.patterns
    M, P = members.count, samples.count
    use_material = options.material_selection and materials.has_glossy
    ctx = mi.BSDFContext()
    timer = Timer(stats)
    l = samples.observer

    # 1. Prefix: camera ray, hit y, shareable? ------------------------------
    ray, si, mat_mode, alpha, shareable, on_emitter = trace_prefix(
        scene, cameras, samples, step, materials, options, M
    )

    # 2. Shift to each member, cheap tests, visibility, density D_i ---------
    # (Opaque: one kernel for every member set of M observers, not one per set.)
    ks = [dr.opaque(mi.UInt32, k) for k in members.ids_host]
    shifts = [shift_to(cameras, si, l, samples.film, samples.lens, k, None) for k in ks]
    native, candidate, vis, density, rho_peak = [], [], [], [], []
    for k, sh in zip(ks, shifts, strict=True):
        native.append(shareable & sh.native)
        candidate.append(shareable & sh.candidate)
        other = candidate[-1] & ~sh.native
        vis.append(native[-1] | (other & visible(scene, sh, other)))
        if density_map is None:
            d = mi.Float(1.0 if step is None else step.spp)
        else:
            pix_k, _ = film.pixel_index(k, sh.film)
            d = dr.gather(mi.Float, density_map, pix_k, other)
            d = dr.select(sh.native, samples.density, d)
        # Tent observers: the native density at x_k also holds the filter's cover(x_k).
        density.append(d * film.coverage(k, sh.film))
        if use_material:
            glossy = candidate[-1] & (mat_mode >= GLOSSY)
            rho_peak.append(sh.si.bsdf().pdf(ctx, sh.si, lobe_peak(sh.si.wi), glossy))

    # 3. Selection: one roulette per member on p_sel(l -> k) = p_jac * p_mat
    g_l = _native_value(native, [sh.g for sh in shifts], mi.Float(0.0))
    wi_l = _native_value(native, [sh.si.wi for sh in shifts], mi.Vector3f(si.wi))
    rng = mi.PCG32(
        size=P, initstate=dr.opaque(mi.UInt64, seed), initseq=mi.UInt64(dr.arange(mi.UInt32, P))
    )
    selected = []
    for i, sh in enumerate(shifts):
        p_sel = mi.Float(1.0)
        if options.jacobian_selection:
            p_sel *= p_jacobian(g_l, sh.g)
        if use_material:
            glossy = candidate[i] & ~native[i] & (mat_mode >= GLOSSY)
            rho_l = sh.si.bsdf().pdf(ctx, sh.si, lobe_peak(wi_l), glossy)
            p_sel *= p_material(rho_l, rho_peak[i], alpha, mat_mode)
        kept = vis[i] & ~native[i] & (rng.next_float32() < p_sel)
        selected.append(native[i] | kept)

    # 4. MIS denominators d_i = sum_j D_j g_j p_sel(j -> k_i) [j eligible] ---
    a = [
        dr.select(eligible_observers(options, vis[j], candidate[j], selected[j]), d * sh.g, 0.0)
        for j, (d, sh) in enumerate(zip(density, shifts, strict=True))
    ]
    total = sum(a[1:], a[0])  # the denominator where every p_sel is 1
    weight = []
    for i, sh in enumerate(shifts):
        if options.jacobian_selection or use_material:
            bsdf_i = sh.si.bsdf() if use_material else None
            denom = mi.Float(a[i])  # (a copy: += on a[i] itself would change it in place)
            for j, sh_j in enumerate(shifts):
                if j == i:
                    continue
                glossy = (a[j] > 0) & (mat_mode >= GLOSSY) if use_material else None
                g_j = sh_j.g if options.jacobian_selection else None
                wi_j = sh_j.si.wi if use_material else None
                rho_i = rho_peak[i] if use_material else None
                denom += term(a[j], False, g_j, wi_j, glossy, sh.g, sh.si, bsdf_i, rho_i,
                              mat_mode, alpha)  # fmt: skip
        else:
            denom = total
        weight.append(dr.select(selected[i], sh.g / denom, 0.0))

    # 5. Shared vertex: member choice, mixture bounce, shared light sample --
    u_member, u_lobe, u_bounce, u_light = vertex_samples_of(sampler, samples, None, patterns)
    n_sel = mi.UInt32(0)
    for s in selected:
        n_sel += mi.UInt32(s)
    pick = dr.minimum(mi.UInt32(u_member * mi.Float(n_sel)), dr.maximum(n_sel, 1) - 1)
    si_m = mi.SurfaceInteraction3f(si)
    seen = mi.UInt32(0)
    for s, sh in zip(selected, shifts, strict=True):
        si_m.wi = dr.select(s & (seen == pick), sh.si.wi, si_m.wi)
        seen += mi.UInt32(s)
    bsdf = si.bsdf()
    bs, _ = bsdf.sample(ctx, si_m, u_lobe, u_bounce, shareable)
    active_em = shareable & (path.max_depth > 1) & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
    ds, em_weight = scene.sample_emitter_direction(si, u_light, True, active_em)
    active_em &= ds.pdf != 0.0
    wo_light = si.to_local(ds.d)
    view_free = materials.view_free(si, shareable)
    si_n = mi.SurfaceInteraction3f(si)
    si_n.wi = mi.Vector3f(0.0, 0.0, 1.0)
    f_n_bounce, pdf_n_bounce = bsdf.eval_pdf(ctx, si_n, bs.wo, view_free)
    f_n_light, pdf_n_light = bsdf.eval_pdf(ctx, si_n, wo_light, view_free & active_em)
    sum_bounce, sum_light = mi.Float(0.0), mi.Float(0.0)
    for s, sh in zip(selected, shifts, strict=True):
        pdf, pdf_light = member_pdfs(
            bsdf, si, sh.si.wi, s, view_free, active_em, bs.wo, wo_light, pdf_n_bounce, pdf_n_light
        )
        sum_bounce += pdf
        sum_light += pdf_light
    # Paper eq. 18: the mixture pdf is the mean of the selected members' pdfs.
    p_mix = dr.select(shareable & (bs.pdf > 0), sum_bounce / mi.Float(n_sel), 0.0)
    p_mix_light = sum_light / mi.Float(n_sel)

    # The suffix; unshared prefixes take their first vertex's own samples.
    L_i = continue_path(scene, sampler, path, ray, si, shareable, bs.wo, p_mix, samples.vertex())
    w_light = dr.select(ds.delta, 1.0, power_heuristic(ds.pdf, p_mix_light))
    light = em_weight * w_light  # Le G / p_L * w_L of the shared light sample

    # 6. Splat: unshared prefixes into their own pixel, shared ones into S --
    native_density = samples.density * film.coverage(l, samples.film)
    splat(film, step, l, samples.film, L_i, 1.0 / native_density, ~shareable)
    free = view_free_radiance(active_em, f_n_light, light, p_mix, f_n_bounce, L_i)
    for i, (k, sh) in enumerate(zip(ks, shifts, strict=True)):
        on = selected[i]
        free_k = mi.Bool(True) if materials.all_view_free else view_free
        front = on & free_k & (mi.Frame3f.cos_theta(sh.si.wi) > 0)
        radiance = dr.select(front, free, 0.0)
        if not materials.all_view_free:
            own, em_own = on & ~free_k, on & active_em & ~free_k
            radiance += own_lobes(sh.si, own, em_own, bs.wo, wo_light, L_i, light, p_mix)
        if path.emission_seen_directly:
            emitter_on = on & on_emitter
            radiance += sh.si.emitter(scene, emitter_on).eval(sh.si, emitter_on)
        splat(film, step, k, sh.film, radiance, weight[i], on)

    # Statistics, counted per prefix in the same kernel.
    counts = [mi.UInt32(0) for _ in range(5)]
    for i, k in enumerate(ks):
        counts[0] += mi.UInt32(candidate[i] & ~native[i])
        counts[1] += mi.UInt32(vis[i] & ~native[i])
        counts[2] += mi.UInt32(selected[i] & ~native[i])
        counts[3] += splats_per_lane(step, k, selected[i])
        if step is not None:
            counts[4] += closed_per_lane(step, k, selected[i])
    timer.lap("fused", film.data, film.weight_sum, film.nonfinite, shareable, *counts)
    passed, visible_shared, kept, shared, outside = (int(dr.sum(c)[0]) for c in counts)
    stats["passed_cheap_tests"] = stats.get("passed_cheap_tests", 0) + passed
    stats["visibility_rays"] = stats.get("visibility_rays", 0) + passed
    stats["visible"] = stats.get("visible", 0) + visible_shared
    stats["kept_by_roulette"] = stats.get("kept_by_roulette", 0) + kept
    Q = int(dr.count(shareable)[0])
    count_stats(stats, step, samples, P, M, Q, shareable, shared, outside)


def _native_value(native: list, values: list, default):
    """The value of the member slot that is the prefix's own observer l."""
    out = default
    for is_native, v in zip(native, values, strict=True):
        out = dr.select(is_native, v, out)
    return out
