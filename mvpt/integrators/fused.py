"""The multi-view method in one kernel per chunk, for rigs of a few observers.

The steps of :mod:`mvpt.integrators.estimator`, scheduled on the chunk's P
prefix lanes only: each prefix handles its M members one after another in
symbolic loops over the member slots (the slots' values in Dr.Jit local
memory between the loops), so the whole chunk is one kernel, as in the
independent method, and its code does not grow with M.  The staged layout
(:mod:`mvpt.integrators.multiview`) keeps every step's results in arrays and
launches a dozen kernels per chunk; on small rigs that bookkeeping is most of
what sharing costs.  Each prefix runs through all M slots (M^2 where a
selection roulette is on, for the denominators), so the staged layout, whose
lanes are only the pairs that pass the cull, takes over above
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
from ..sharing.weights import technique_density, term
from . import estimator as est
from .context import Chunk, RenderContext
from .timing import closed_per_lane, splats_per_lane

#: With a selection roulette on (Jacobian, or material in a scene with glossy
#: lobes) the denominators are O(M^2) terms per prefix: fused up to this many
#: members only.
PAIRWISE_MAX_MEMBERS = 9
#: The member slots' memory holds at least this many entries, so that rigs of
#: up to that many views share one kernel; a larger rig's holds its own count.
SLOTS_MIN_CAPACITY = 25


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
    # Each lane splats once per member: the film's scatter mode is chosen for that.
    with film.repeated_splats(1 + chunk.members.count):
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
    scene, path = ctx.scene, ctx.path
    film, samples, step = chunk.film, chunk.samples, chunk.step

    # 1. Prefix: camera ray, hit y, shareable? ------------------------------
    ray, si, mode, alpha, shareable, on_emitter = est.trace_prefix(ctx, chunk)

    # 2.-4. Shift, visibility, selection, weights (one member slot after another)
    sl = _slots(ctx, chunk, si, mode, alpha, shareable)

    # 5. Shared vertex and the suffix ----------------------------------------
    v, p_mix, light, own = _shared_vertex(ctx, chunk, sl, si, shareable)
    # Unshared prefixes take their first vertex's own samples.
    first_vertex = samples.vertex()
    first_emission = ctx.first_emission(film, samples.observer, samples.film)
    L_i = est.continue_path(
        scene, chunk.sampler, path, ray, si, shareable, v.bs.wo, p_mix, first_vertex,
        first_emission,
    )  # fmt: skip

    # 6. Splat: unshared prefixes into their own pixel, shared ones into S --
    est.splat_native(film, step, samples, L_i, ~shareable, chunk.extra_map)
    free = est.view_free_radiance(v, light, p_mix, L_i)
    shared = est.SharedSplat(est.Lanes(), v, p_mix, light, free, L_i, on_emitter)
    _splat_members(ctx, chunk, sl, si, shared, own)

    # The counters with the splats (sums of unevaluated counters would be
    # kernels of their own, computing them again).
    counts = sl.counts
    chunk.evaluate(shareable, *counts)
    totals = [dr.sum(c) for c in counts] + [mi.UInt32(dr.count(shareable))]
    return (*totals, shareable) if step is not None else tuple(totals)


@dataclass
class _Slots:
    """What steps 2-4 leave per member slot i, in local memory (one entry per
    slot; flags as UInt32: a Bool buffer gives invalid LLVM IR in Dr.Jit 1.5),
    and per prefix.  A loop that writes a buffer carries it in its state (one
    it only captured would be dropped with the loop's body)."""

    count: mi.UInt32  # M (opaque)
    capacity: int  # the buffers' entries (>= M)
    ids: mi.UInt32  # k_i, the chunk's member observers
    selected: dr.Local  # [k_i in S]
    g: dr.Local  # g_i
    wi: dr.Local  # k_i's view direction at y (local frame)
    denominators: dr.Local | None  # d_i (a selection roulette on), else all are `denominator`
    denominator: mi.Float | None  # sum_j a_j (no roulette: every slot's)
    n_selected: mi.UInt32  # n_S
    counts: list  # per prefix: passed, visible, kept, splats, outside (motion)


def _shift(ctx: RenderContext, chunk: Chunk, si, k):
    """The shift of each lane's prefix to observer ``k`` (the same in every loop)."""
    samples = chunk.samples
    return shift_to(ctx.cameras, si, samples.observer, samples.film, samples.lens, k, None)


def _slots(ctx: RenderContext, chunk: Chunk, si, mode, alpha, shareable) -> _Slots:
    """Steps 2-4, one loop over the member slots: shift, cheap tests,
    visibility, D_i, the roulette, a_i; then the MIS denominators."""
    options, materials, samples = ctx.options, ctx.materials, chunk.samples
    film, density_map, step = chunk.film, chunk.density_map, chunk.step
    use_material = options.material_selection and materials.has_glossy
    # The member count opaque and the slots' memory sized for the rig (every
    # member set of a render fits; slots for the bound would cost small rigs
    # time) and at least SLOTS_MIN_CAPACITY: one kernel for every member set of
    # any rig up to that size.
    M = dr.opaque(mi.UInt32, chunk.members.count)
    capacity = max(ctx.cameras.count, SLOTS_MIN_CAPACITY)
    ids = chunk.members.observer
    lanes = est.Lanes()  # every value is the lane's own prefix's
    l = samples.observer

    # The native observer's own g_l and view direction (the roulette's p_sel(l -> k)).
    g_l = wi_l = None
    if options.jacobian_selection:
        is_member = dr.gather(mi.UInt32, chunk.members.slot, l) < M
        g_l = dr.select(shareable & is_member, _shift(ctx, chunk, si, l).g, 0.0)
    if use_material:
        wi_l = mi.Vector3f(si.wi)  # (the native shift keeps y's own wi)
    # (The width of the lanes' arrays, not samples.count: a frozen launch
    # replays for any width, mvpt.integrators.frozen.)
    P = dr.width(samples.observer)
    rng = mi.PCG32(
        size=P,
        initstate=opaque(mi.UInt64, chunk.seed),
        initseq=mi.UInt64(dr.arange(mi.UInt32, P)),
    )
    selected = dr.alloc_local(mi.UInt32, capacity, dr.zeros(mi.UInt32))
    g = dr.alloc_local(mi.Float, capacity, dr.zeros(mi.Float))
    wi = dr.alloc_local(mi.Vector3f, capacity, dr.zeros(mi.Vector3f))
    a = dr.alloc_local(mi.Float, capacity, dr.zeros(mi.Float))
    rho = dr.alloc_local(mi.Float, capacity, dr.zeros(mi.Float)) if use_material else None
    counts = [mi.UInt32(0) for _ in range(5)]

    def body(i, rng, selected, g, wi, a, rho, sum_a, n_sel, counts):
        k = dr.gather(mi.UInt32, ids, i)
        sh = _shift(ctx, chunk, si, k)
        native = shareable & sh.native
        candidate = shareable & sh.candidate
        vis, other = est.visibility(ctx.scene, sh, native, candidate)
        density = est.member_density(film, density_map, step, k, sh, lanes, samples.density, other)
        glossy = rho_i = None
        if use_material:
            glossy = candidate & (mode >= GLOSSY)
            rho_i = est.peak_pdf(sh, glossy)
            rho[i] = rho_i
        # 3. Selection: one roulette per member on p_sel(l -> k_i).
        u = rng.next_float32()
        s = est.roulette(sh, native, vis, u, g_l, wi_l, glossy, rho_i, mode, alpha)
        # a_i = D_i g_i [i eligible], the terms of the denominators.
        a_i = technique_density(est.eligible_observers(options, vis, candidate, s), density, sh.g)
        selected[i], g[i], wi[i], a[i] = mi.UInt32(s), sh.g, sh.si.wi, a_i
        counts[0] += mi.UInt32(other)
        counts[1] += mi.UInt32(vis & ~native)
        counts[2] += mi.UInt32(s & ~native)
        counts[3] += splats_per_lane(step, k, s)
        if step is not None:
            counts[4] += closed_per_lane(step, k, s)
        return i + 1, rng, selected, g, wi, a, rho, sum_a + a_i, n_sel + mi.UInt32(s), counts

    state = (mi.UInt32(0), rng, selected, g, wi, a, rho, mi.Float(0.0), mi.UInt32(0), counts)
    state = dr.while_loop(state, lambda i, *_: i < M, body, label="fused_slots")
    _, _, selected, g, wi, a, rho, sum_a, n_sel, counts = state

    # 4. MIS weights w_i = g_i / sum_j D_j g_j p_sel(j -> k_i) [j eligible]:
    # without a roulette p_sel = 1 and every slot's sum is sum_j a_j.
    if not (options.jacobian_selection or use_material):
        return _Slots(M, capacity, ids, selected, g, wi, None, sum_a, n_sel, counts)
    denominators = _pairwise_denominators(
        si, mode, alpha, M, capacity, g, wi, a, rho, options.jacobian_selection, use_material
    )
    return _Slots(M, capacity, ids, selected, g, wi, denominators, None, n_sel, counts)


def _pairwise_denominators(si, mode, alpha, M, capacity, g, wi, a, rho, use_jacobian, use_material):
    """d_i = a_i + sum_{j != i} a_j p_sel(j -> k_i) for every slot i (a selection
    roulette on), j in slot order; in local memory."""
    bsdf = si.bsdf()
    denominators = dr.alloc_local(mi.Float, capacity, dr.zeros(mi.Float))

    def outer(i, denominators):
        si_i = mi.SurfaceInteraction3f(si)
        si_i.wi = wi[i]
        g_i, rho_i = g[i], rho[i] if use_material else None

        def inner(j, denom):
            a_j = a[j]
            glossy = (a_j > 0) & (mode >= GLOSSY) & (j != i) if use_material else None
            g_j = g[j] if use_jacobian else None
            wi_j = wi[j] if use_material else None
            t = term(a_j, False, g_j, wi_j, glossy, g_i, si_i, bsdf, rho_i, mode, alpha)
            return j + 1, dr.select(j != i, denom + t, denom)

        state = (mi.UInt32(0), mi.Float(a[i]))
        _, denominators[i] = dr.while_loop(state, lambda j, _: j < M, inner, label="fused_pairs")
        return i + 1, denominators

    _, denominators = dr.while_loop(
        (mi.UInt32(0), denominators), lambda i, _: i < M, outer, label="fused_denominators"
    )
    return denominators


def _shared_vertex(ctx: RenderContext, chunk: Chunk, sl: _Slots, si, shareable):
    """Step 5 per prefix: the member choice, the mixture bounce, the shared
    light sample; returns (vertex, p_mix, Le G / p_L w_L, and per slot f_i(w_o),
    f_i(w_L) in local memory, or None where every lobe is view-free)."""
    M = sl.count
    u_member, u_lobe, u_bounce, u_light = est.vertex_samples_of(
        chunk.sampler, chunk.samples, None, chunk.patterns
    )
    # The floor(u n_S)-th selected member's view direction.
    n_sel = sl.n_selected
    pick = dr.minimum(mi.UInt32(u_member * mi.Float(n_sel)), dr.maximum(n_sel, 1) - 1)

    def choose(i, wi_m, seen):
        s = sl.selected[i]
        return i + 1, dr.select((s != 0) & (seen == pick), sl.wi[i], wi_m), seen + s

    state = (mi.UInt32(0), mi.Vector3f(si.wi), mi.UInt32(0))
    _, wi_m, _ = dr.while_loop(state, lambda i, *_: i < M, choose, label="fused_member")
    v = est.sample_shared_vertex(
        ctx.scene, ctx.path, ctx.materials, si, wi_m, shareable, u_lobe, u_bounce, u_light
    )

    # p_mix's sums over S: sum pdf_k(w_o), sum pdf_k(w_L); with lobes that are
    # not view-free, each member's f_k at both directions from the same
    # evaluations, kept for its splat.
    keep = not ctx.materials.all_view_free
    zero = dr.zeros(mi.Spectrum)
    f_bounce = dr.alloc_local(mi.Spectrum, sl.capacity, zero) if keep else None
    f_light = dr.alloc_local(mi.Spectrum, sl.capacity, zero) if keep else None

    def add(i, sum_bounce, sum_light, f_bounce, f_light):
        on = sl.selected[i] != 0
        if keep:
            pdf, pdf_light, own = est.member_pdfs(v, si, sl.wi[i], on, values=True)
            f_bounce[i], f_light[i] = own.f_bounce, own.f_light
        else:
            pdf, pdf_light = est.member_pdfs(v, si, sl.wi[i], on)
        return i + 1, sum_bounce + pdf, sum_light + pdf_light, f_bounce, f_light

    state = (mi.UInt32(0), mi.Float(0.0), mi.Float(0.0), f_bounce, f_light)
    state = dr.while_loop(state, lambda i, *_: i < M, add, label="fused_pdfs")
    _, sum_bounce, sum_light, f_bounce, f_light = state
    p_mix, light = est.mixture(v, shareable, sum_bounce, sum_light, n_sel)
    return v, p_mix, light, ((f_bounce, f_light) if keep else None)


def _splat_members(ctx: RenderContext, chunk: Chunk, sl: _Slots, si, shared, own) -> None:
    """Step 6 per member slot: w_i (Le_i + f_i(w_L) Le G / p_L w_L + f_i(w_o) L_i / p_mix)
    into k_i's film, the shift to k_i computed again (cheaper than kept);
    ``own``: the slots' f_i from step 5."""
    M = sl.count
    scene, materials, film, step = ctx.scene, ctx.materials, chunk.film, chunk.step

    def body(i):
        k = dr.gather(mi.UInt32, sl.ids, i)
        sh = _shift(ctx, chunk, si, k)
        s = sl.selected[i] != 0
        d = sl.denominator if sl.denominators is None else sl.denominators[i]
        w = est.mis_weight(s, sh.g, d)
        values = None if own is None else est.OwnLobe(own[0][i], own[1][i])
        est.splat_member(
            scene, materials, film, step, k, sh, s, w, shared, values, chunk.extra_map,
            ctx.emission_map,
        )  # fmt: skip
        return (i + 1,)

    dr.while_loop((mi.UInt32(0),), lambda i: i < M, body, label="fused_splats")
