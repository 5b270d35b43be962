"""The multi-view method in stages: one path per native sample, shared with the other observers.

The steps of :mod:`mvpt.integrators.estimator`, scheduled as stages over
arrays.  Per chunk of P native samples (prefixes) and its M member observers
(all K observers of a static scene; those open at the chunk's time in motion
passes), pair lanes (:mod:`mvpt.sharing.pairs`) for the Q prefixes whose hit
is shareable, each prefix's for the members that may see its hit only:

1. prefix (P lanes): native observer l, film point, lens sample u; primary
   ray; hit y; is y shareable (:mod:`mvpt.sharing.materials`)?  The Q
   shareable ones are gathered (compacted): camera rays that miss and
   unshared surfaces get no pair lanes;
2. pair lanes (:func:`candidate_pairs`): the observers of y's bin in the view
   table (:mod:`mvpt.sharing.cull`, a superset of those that pass the cheap
   tests), then, where many fail, only those that pass them; shift + cheap
   tests (:mod:`mvpt.sharing.shift`), film densities g_k, native densities
   D_k, one shadow ray per candidate (V_k);
3. selection (pair lanes): one Russian roulette on p_sel(l -> k) decides the
   set S of observers that receive the path (l always);
4. MIS denominators and weights (pair lanes, :mod:`mvpt.sharing.weights`);
5. the shared vertex (Q lanes): the bounce from the uniform mixture of the
   lobes of S, one light sample, MIS-weighted against the mixture; the rest
   of the path (P lanes) by :func:`~mvpt.integrators.pathcore.trace_path`;
   prefixes whose y is not shareable continue there from the camera ray;
6. splat (pair lanes): each k in S gets
   ``g_k / denom_k * (Le_k + f_k(w_L) Le G / p_L * w_L + f_k(w_o) / p_mix * L_i)``.

Sharing off (``share = False``) makes every y unshareable: the estimator is
then the independent method exactly.

Each stage's kernels do not grow with M, and a prefix's work grows with the
observers that may see its hit rather than with M, so this layout serves
large rigs; rigs of up to ``MultiviewSettings.fused_max_members`` observers
run the same steps in one kernel per chunk (:mod:`mvpt.integrators.fused`),
every prefix testing every member.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi

from ..sharing.materials import GLOSSY
from ..sharing.pairs import PairLanes
from ..sharing.shift import PairShift, PrefixRecord, shift_pairs
from ..sharing.weights import denominators, technique_density
from . import estimator as est
from .context import Chunk, RenderContext
from .pathcore import trace_path
from .sobol import VertexSamples
from .timing import contributions, outside_shutter
from .wavefront import NativeSamples

#: The statistics and stage timings (re-exported: the renderer reads them here).
STAT_KEYS, TIME_KEYS = est.STAT_KEYS, est.TIME_KEYS


def _count(mask) -> int:
    return int(dr.count(mask)[0]) if dr.width(mask) else 0


def render_chunk(ctx: RenderContext, chunk: Chunk) -> None:
    """Trace one chunk of shared paths and splat every contribution.

    ``chunk.density_map`` holds the native density n(p) / n_ref of every
    global pixel for adaptive passes (None: uniform, D = 1); ``chunk.step``
    (motion passes): the time of this chunk, who is open, the time weights;
    ``chunk.members``: the observers that share paths here (all, or those
    open at t); ``chunk.patterns`` (uniform passes): the shared vertex's
    bounce and light samples from one pattern per pass, else the sampler's.
    """
    scene, path, stats = ctx.scene, ctx.path, ctx.stats
    film, samples, step = chunk.film, chunk.samples, chunk.step
    M, P = chunk.members.count, samples.count
    timer = est.Timer(stats)

    # 1. Prefix ------------------------------------------------------------
    ray, si, mode, alpha, shareable, on_emitter = est.trace_prefix(ctx, chunk)
    # Pair lanes for the Q shareable prefixes only, gathered (``_q``).  What
    # the prefix kernel computes is evaluated first, the native samples
    # included, so that no later gather recomputes it in a kernel of its own.
    dr.eval(si, mode, alpha, shareable, on_emitter, samples.observer, samples.film, samples.lens)
    q_index = dr.compress(shareable)
    Q = dr.width(q_index)
    timer.lap("prefix", si, mode, alpha, shareable, on_emitter, q_index)
    if Q == 0:
        first = samples.vertex()
        first_emission = ctx.first_emission(film, samples.observer, samples.film)
        L = trace_path(
            scene, chunk.sampler, ray, path, mi.Bool(True), first_vertex=first,
            first_emission=first_emission,
        )  # fmt: skip
        est.splat_native(film, step, samples, L)
        timer.lap("suffix", *film.arrays)
        est.count_stats(stats, step, samples, P, M, 0, None, 0, 0, 0, 0, 0)
        return

    # 2.-4. Shift, visibility, selection, weights (pair lanes) ---------------
    si_q = dr.gather(mi.SurfaceInteraction3f, si, q_index)
    pl = _pair_lanes(ctx, chunk, si, si_q, mode, alpha, q_index, timer)
    k, sh, selected = pl.k, pl.shift, pl.selected

    # 5. Shared vertex (Q lanes) and the suffix (P lanes) --------------------
    v, p_mix, light = _shared_vertex(ctx, chunk, pl, si_q, q_index)
    # The shared vertex's values scattered to the chunk's lanes.
    wo_p = dr.zeros(mi.Vector3f, P)
    dr.scatter(wo_p, v.bs.wo, q_index)
    p_mix_p = dr.zeros(mi.Float, P)
    dr.scatter(p_mix_p, p_mix, q_index)
    first_vertex = unshared_vertex(samples, shareable)
    first_emission = ctx.first_emission(film, samples.observer, samples.film)
    L_i = est.continue_path(
        scene, chunk.sampler, path, ray, si, shareable, wo_p, p_mix_p, first_vertex,
        first_emission,
    )  # fmt: skip
    timer.lap("suffix", L_i, light)

    # 6. Splat --------------------------------------------------------------
    est.splat_native(film, step, samples, L_i, ~shareable, chunk.extra_map)
    free = est.view_free_radiance(v, light, p_mix, dr.gather(mi.Spectrum, L_i, q_index))
    shared = est.SharedSplat(pl.lanes, v, p_mix, light, free, L_i, on_emitter)
    est.splat_member(
        scene, ctx.materials, film, step, k, sh, selected, pl.weight, shared,
        point_density=chunk.extra_map, emission_map=ctx.emission_map,
    )  # fmt: skip
    # The statistics' masks in the splat's kernel.
    timer.lap("splat", *film.arrays, *pl.counts)

    passed, seen, kept = (_count(c) for c in pl.counts)
    outside = 0 if step is None else outside_shutter(step, k, selected)
    splats = contributions(step, k, selected)
    est.count_stats(
        stats, step, samples, P, M, Q, shareable, passed, seen, kept, splats, outside, pl.culled
    )


@dataclass
class _PairStage:
    """What stages 2-4 leave on the pair lanes for the shared vertex and the splat."""

    pairs: PairLanes
    lanes: est.Lanes  # how a pair lane reads its prefix's values
    k: mi.UInt32  # the member observer
    shift: PairShift
    selected: mi.Bool  # k in S
    weight: mi.Float  # w_k
    wi: mi.Vector3f  # the local direction towards k at y
    counts: tuple  # the statistics' masks: passed the cheap tests, visible, kept
    culled: int  # (prefix, member) pairs given no lane (mvpt.sharing.cull)


#: The lanes that fail the cheap tests are compacted away (a kernel of the
#: cheap tests alone, and a compaction) where the chunk before left more than
#: this share of its listed lanes failing; where nearly all pass (a grid of
#: cameras that all see the same points) that pass costs more than it saves,
#: and the stages mask the few lanes that fail instead.  Either way the same
#: lanes take part: no value depends on it.
COMPACT_ABOVE_FAILING = 0.25


def candidate_pairs(
    ctx: RenderContext, chunk: Chunk, si, si_q, q_index, timer
) -> tuple[PairLanes, int, PrefixRecord]:
    """The pair lanes of the Q shareable prefixes, how many (prefix, member)
    pairs were given no lane, and what the cheap tests read of the prefixes.

    Each prefix is given lanes for the observers of its hit's bin in the view
    table (``ctx.cull``, :class:`~mvpt.sharing.cull.ViewCull`; without one,
    every member), its own observer l among them.  Where many of them fail the
    cheap tests (:func:`~mvpt.sharing.shift.shift_to`; see
    COMPACT_ABOVE_FAILING) those tests run first, on these lanes only, and
    the lanes that fail are dropped.  The table lists a superset of the
    observers that pass the cheap tests, so the lanes that pass are the same
    as with every member tested: the estimator's values do not change.
    """
    samples, members = chunk.samples, chunk.members
    Q, M = dr.width(q_index), members.count
    l = dr.gather(mi.UInt32, samples.observer, q_index)
    record = PrefixRecord.of(si_q, dr.gather(mi.Point2f, samples.lens, q_index), l)
    cull = ctx.cull
    if cull is None:
        entries = members.observer
        start, length = dr.zeros(mi.UInt32, Q), dr.full(mi.UInt32, M, Q)
    else:
        b = cull.bin_of(si_q.p, record.n_side)
        entries = cull.entries
        start, length = dr.gather(mi.UInt32, cull.start, b), dr.gather(mi.UInt32, cull.count, b)
    pairs = PairLanes.from_lists(Q, M, entries, start, length, l)
    member = dr.gather(mi.UInt32, members.slot, pairs.k) < M
    if ctx.failing_pairs > COMPACT_ABOVE_FAILING:
        keep = record.pair_tests(ctx.cameras, pairs.p, pairs.k) & member
        dr.eval(keep, member)
        culled = Q * M - _count(member)
        listed = pairs.lanes
        pairs = pairs.compress(keep)
        # The share of the listed lanes that failed (the next chunk's choice).
        ctx.failing_pairs = 1.0 - pairs.lanes / max(listed, 1)
    else:
        culled = Q * M - (_count(member) if cull is not None else pairs.lanes)
    timer.lap("cull", pairs.p, pairs.k, pairs.offset, pairs.count, pairs.native)
    return pairs, culled, record


def _pair_lanes(ctx: RenderContext, chunk: Chunk, si, si_q, mode, alpha, q_index, timer):
    """Stages 2-4 on the pair lanes: shift, cheap tests, visibility, D_k, the
    roulette and the MIS weights."""
    options, materials, samples = ctx.options, ctx.materials, chunk.samples
    use_material = options.material_selection and materials.has_glossy
    pairs, culled, record = candidate_pairs(ctx, chunk, si, si_q, q_index, timer)
    k = pairs.k
    sh = shift_pairs(
        ctx.cameras, si, samples.observer, samples.film, samples.lens, pairs, q_index, record
    )
    # (The table lists observers whose shutter may be closed at t: motion passes.)
    if ctx.cull is not None and chunk.step is not None:
        sh.candidate &= dr.gather(mi.UInt32, chunk.members.slot, k) < chunk.members.count
    # A pair lane reads its prefix's values from the chunk's arrays (sh.lane),
    # not from ``_q`` copies: a gather from a gathered array takes a kernel.
    lanes = est.Lanes(chunk=sh.lane, vertex=pairs.p)
    mode_k = dr.gather(mi.UInt32, mode, sh.lane)
    alpha_k = dr.gather(mi.Float, alpha, sh.lane)
    vis, shared_pair = est.visibility(ctx.scene, sh, sh.native, sh.candidate)
    # rho_k(w_k): k's own lobe at its peak, for the material selection.
    glossy = sh.candidate & (mode_k >= GLOSSY)
    rho_kk = est.peak_pdf(sh, glossy) if use_material else mi.Float(1)
    wi = mi.Vector3f(sh.si.wi)
    film, density_map, step = chunk.film, chunk.density_map, chunk.step
    density = est.member_density(
        film, density_map, step, k, sh, lanes, samples.density, sh.candidate
    )
    timer.lap("visibility", vis, sh.g, wi, rho_kk, sh.film, sh.candidate, density)

    # 3. Selection: one roulette on p_sel(l -> k), l's values at its pair lane l_e.
    l_e = dr.gather(mi.UInt32, pairs.native, pairs.p)
    g_l = dr.gather(mi.Float, sh.g, l_e) if options.jacobian_selection else None
    wi_l = dr.gather(mi.Vector3f, wi, l_e) if use_material else None
    E = pairs.lanes
    rng = mi.PCG32(
        size=E,
        initstate=dr.opaque(mi.UInt64, chunk.seed),
        initseq=mi.UInt64(dr.arange(mi.UInt32, E)),
    )
    u = rng.next_float32()
    selected = est.roulette(sh, sh.native, vis, u, g_l, wi_l, glossy, rho_kk, mode_k, alpha_k)

    # 4. MIS weights --------------------------------------------------------
    eligible = est.eligible_observers(options, vis, sh.candidate, selected)
    dr.eval(eligible, selected)
    a = technique_density(eligible, density, sh.g)
    denom = denominators(
        pairs, si_q, a, sh.g, wi, rho_kk, mode_k, alpha_k,
        options.jacobian_selection, use_material, selected,
    )  # fmt: skip
    weight = est.mis_weight(selected, sh.g, denom)
    timer.lap("selection", weight, selected)
    counts = (shared_pair, vis & ~sh.native, selected & ~sh.native)
    if not pairs.compacted:  # the share of the lanes that failed (the next chunk's choice)
        ctx.failing_pairs = 1.0 - (pairs.P + _count(shared_pair)) / max(E, 1)
    return _PairStage(pairs, lanes, k, sh, selected, weight, wi, counts, culled)


def _shared_vertex(ctx: RenderContext, chunk: Chunk, pl: _PairStage, si_q, q_index):
    """Stage 5 on the Q lanes: the member choice, the mixture bounce, the
    shared light sample; returns (vertex, p_mix, Le G / p_L w_L)."""
    pairs = pl.pairs
    u_member, u_lobe, u_bounce, u_light = est.vertex_samples_of(
        chunk.sampler, chunk.samples, q_index, chunk.patterns
    )
    n_sel, member = pairs.choose(pl.selected, u_member)
    wi_m = dr.gather(mi.Vector3f, pl.wi, member)
    v = est.sample_shared_vertex(
        ctx.scene, ctx.path, ctx.materials, si_q, wi_m, mi.Bool(True), u_lobe, u_bounce, u_light
    )
    # The members' pdfs summed in one loop on Q lanes; their values are left
    # to the splat's kernel: no pair-lane array is stored here.
    sum_bounce, sum_light = mixture_sums(pairs, si_q, pl.wi, pl.selected, v)
    p_mix, light = est.mixture(v, mi.Bool(True), sum_bounce, sum_light, n_sel)
    # One kernel for the whole shared vertex, what the splat gathers included.
    dr.eval(
        v.bs, v.ds, v.em_weight, v.active_em, member, v.f_n_bounce, v.f_n_light, p_mix, light,
        v.wo_light, v.view_free, v.side,
    )  # fmt: skip
    return v, p_mix, light


def unshared_vertex(samples: NativeSamples, shareable: mi.Bool) -> VertexSamples | None:
    """The first-vertex samples of the suffix's lanes at depth 0, the unshared
    prefixes (the shareable ones used theirs at y): computed on those lanes
    only (few of them) and scattered into the chunk's lanes (0 elsewhere)."""
    if samples.vertex_seed is None:
        return None  # the sampler's
    lanes = dr.compress(~shareable)
    if dr.width(lanes) == 0:
        return None  # (no lane at depth 0: the sampler's samples, unused)
    v = samples.vertex(lanes)
    P = dr.width(shareable)

    def spread(x):
        out = dr.zeros(type(x), P)
        dr.scatter(out, x, lanes)
        return out

    return VertexSamples(
        light=spread(v.light), bounce=spread(v.bounce), lobe=spread(v.lobe), member=mi.Float(0.0)
    )


@dr.syntax
def mixture_sums(pairs, si, wi, on, v):
    """Per prefix, sum over its members k that receive it (``on``) of pdf_k(w_o)
    and pdf_k(w_L) (:func:`~mvpt.integrators.estimator.member_pdfs`): n_S times
    the mixture pdfs, one symbolic loop over each prefix's lanes, on the Q lanes."""
    first, n = pairs.offset, pairs.count
    sum_bounce, sum_light = mi.Float(0.0), mi.Float(0.0)
    i = mi.UInt32(0)
    while dr.hint(i < n, label="mvpt mixture pdfs"):
        e = first + i
        on_e = dr.gather(mi.Bool, on, e)
        wi_e = dr.gather(mi.Vector3f, wi, e, on_e)
        pdf, pdf_light = est.member_pdfs(v, si, wi_e, on_e)
        sum_bounce += pdf
        sum_light += pdf_light
        i += 1
    return sum_bounce, sum_light
