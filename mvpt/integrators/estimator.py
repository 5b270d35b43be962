"""The multi-view estimator's steps, written once for its two layouts.

A path starts as a *prefix*: native observer l, film point x_l, lens sample u,
camera ray, hit y.  Where y is shareable it is handed to the chunk's member
observers k; a *member lane* holds one (prefix, k).  The staged layout
(:mod:`mvpt.integrators.multiview`) stores member lanes as pair lanes
(:mod:`mvpt.sharing.pairs`), the fused one (:mod:`mvpt.integrators.fused`)
keeps one prefix per lane and runs the member slots one after another in
symbolic loops.  Both call the steps below; only the sums and the choice
over a prefix's members are the layouts' own.

Per member lane (prefix p, observer k; the shift to k: x_k, g_k = |dx_k/dA_y|):

    D_k        = n(pixel of x_k) / n_ref * cover_k(x_k)                    member_density
    V_k        = [k = l] or [the shadow ray y -> k's near plane is free]   visibility
    p_sel(j -> k) = p_jac(g_j, g_k) p_mat(rho_k(w_j) / rho_k(w_k))         (sharing.selection)
    k in S     = [k = l] or V_k [xi_k < p_sel(l -> k)]                     roulette
    a_j        = D_j g_j [j eligible]                                      (sharing.weights)
    w_k        = g_k / sum_j a_j p_sel(j -> k)                             mis_weight

Per prefix (the shared vertex, :func:`sample_shared_vertex`): one member m of
S drawn uniformly, w_o ~ f_m; p_mix(w) = (1 / n_S) sum_{k in S} pdf_k(w)
(:func:`member_pdfs`, summed by the layout); one light sample w_L with the
power heuristic against p_mix; the rest of the path L_i (:func:`continue_path`).

Per member lane again (:func:`splat_member`), k in S receives

    w_k (Le_k(y) + f_k(w_L) Le G / p_L w_L(p_L, p_mix) + f_k(w_o) L_i / p_mix).

docs/derivations.md derives the measure, the shift, g_k and the weight.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi

from ..job import MultiviewSettings
from ..sharing.materials import DIFFUSE, NONE, SHARP_MAX_VIEWS
from ..sharing.selection import lobe_peak, p_select
from ..sharing.shift import PairShift, visible
from .pathcore import power_heuristic, trace_path
from .timing import contributions, outside_shutter, splat
from .view_patterns import BOUNCE, LIGHT
from .wavefront import NativeSamples

#: A deliberately broken estimator, for the test that must fail on it: sharp
#: lobes left unshared only where observer 0 traced them (a choice that
#: depends on the native view, not on y alone).
BROKEN_SHARP = False

STAT_KEYS = (
    "paths",
    "shareable_paths",
    "candidate_shifts",
    "culled_shifts",
    "passed_cheap_tests",
    "visible",
    "kept_by_roulette",
    "contributions",
    "camera_rays",
    "visibility_rays",
)
#: Seconds per stage; "cull": the staged layout's pair lanes (mvpt.sharing.cull, the
#: cheap tests); "fused": the chunks of mvpt.integrators.fused, one kernel each.
TIME_KEYS = ("prefix", "cull", "visibility", "selection", "suffix", "splat", "fused")


class Timer:
    """Wall time per stage; each stage ends with the kernels it launched."""

    def __init__(self, stats: dict):
        self.stats = stats.setdefault("seconds_split", dict.fromkeys(TIME_KEYS, 0.0))
        self.t = time.perf_counter()

    def lap(self, key: str, *arrays) -> None:
        dr.eval(*arrays)
        dr.sync_thread()
        now = time.perf_counter()
        self.stats[key] += now - self.t
        self.t = now


@dataclass
class Lanes:
    """How a member lane reads the values of its prefix.

    ``chunk``: the chunk lane of each member lane's prefix, for arrays over
    the chunk's P lanes; ``vertex``: its index into the shared vertex's
    arrays.  None (fused): the lane is the prefix's own, values are read as
    they are."""

    chunk: mi.UInt32 | None = None
    vertex: mi.UInt32 | None = None

    def of_chunk(self, tp, x, active=True):
        return x if self.chunk is None else dr.gather(tp, x, self.chunk, active)

    def of_vertex(self, tp, x, active=True):
        return x if self.vertex is None else dr.gather(tp, x, self.vertex, active)


# 1. Prefix -----------------------------------------------------------------


def trace_prefix(ctx, chunk):
    """The camera ray of every native sample, its hit y, y's material mode and
    alpha, whether y is shared (``shareable``) and whether it is on an emitter."""
    scene, materials, options = ctx.scene, ctx.materials, ctx.options
    samples, step, M = chunk.samples, chunk.step, chunk.members.count
    ray = ctx.cameras.sample_ray(
        samples.observer, samples.film, samples.lens, 0.0 if step is None else step.t
    )
    si = scene.ray_intersect(ray, mi.RayFlags.All, coherent=True)
    mat_mode, alpha = materials.lookup(si, True)
    shareable = si.is_valid() & (mat_mode != NONE)
    if options.share_min_alpha > 0:  # decided by y alone: the same in every view (unbiased)
        shareable &= (mat_mode == DIFFUSE) | (alpha >= options.share_min_alpha)
    few_views = ctx.cameras.count <= SHARP_MAX_VIEWS
    if materials.has_glossy and few_views and not options.share_sharp_lobes:  # likewise
        spread = ctx.cameras.spread_at(si.p)
        sharp = materials.too_sharp_to_share(si, mat_mode, alpha, spread, options.unshared_alpha)
        if BROKEN_SHARP:
            sharp &= samples.observer == 0
        shareable &= ~sharp
    if not options.share or M == 1:
        shareable &= False
    on_emitter = si.emitter(scene) != None  # noqa: E711 (Dr.Jit pointer comparison)
    if not options.share_emitters:
        shareable &= ~on_emitter
    return ray, si, mat_mode, alpha, shareable, on_emitter


# 2. Member lanes: visibility and density -----------------------------------


def visibility(scene: mi.Scene, sh: PairShift, native, candidate) -> tuple[mi.Bool, mi.Bool]:
    """(V_k, other): V_k = [k = l] or, for the ``other`` candidates (passed the
    cheap tests, k != l), one shadow ray from y to k's near plane."""
    other = candidate & ~native
    return native | (other & visible(scene, sh, other)), other


def member_density(film, density_map, step, k, sh: PairShift, lanes: Lanes, native_d, active):
    """D_k: the native density of the pixel of k that y lands in, times the
    filter's cover of x_k (tent, gaussian).  Uniform passes: a literal (motion:
    the step's spp); adaptive passes: read from ``density_map`` where
    ``active``, the prefix's own density ``native_d`` (P lanes) for k = l."""
    if density_map is None:
        d = mi.Float(1.0 if step is None else step.spp)
    else:
        pix_k, _ = film.pixel_index(k, sh.film)
        d = dr.gather(mi.Float, density_map, pix_k, active)
        d = dr.select(sh.native, lanes.of_chunk(mi.Float, native_d), d)
    return d * film.coverage(k, sh.film)


def peak_pdf(sh: PairShift, glossy) -> mi.Float:
    """rho_k(w_k): k's BSDF sampling pdf at its own lobe's peak (material selection)."""
    return sh.si.bsdf().pdf(mi.BSDFContext(), sh.si, lobe_peak(sh.si.wi), glossy)


# 3. Selection and weight ---------------------------------------------------


def roulette(sh: PairShift, native, vis, u, g_l, wi_l, glossy, rho_peak, mode, alpha) -> mi.Bool:
    """k in S: [k = l] or V_k [u < p_sel(l -> k)], one uniform ``u`` per lane;
    ``g_l`` (None: no Jacobian selection) and ``wi_l`` (None: no material
    selection) are the native observer's.  p_sel is the function the
    denominators use (:func:`mvpt.sharing.weights.term`)."""
    bsdf = None if wi_l is None else sh.si.bsdf()
    glossy = None if wi_l is None else glossy & ~native
    p_sel = p_select(g_l, sh.g, wi_l, sh.si, bsdf, glossy, rho_peak, alpha, mode)
    return native | (vis & ~native & (u < p_sel))


def eligible_observers(options: MultiviewSettings, vis, candidate, selected) -> mi.Bool:
    """The members j whose term D_j g_j p_sel(j -> k) enters the denominators:
    those that could have produced the prefix (unbiased), or the study
    variants' approximations (mvpt.sharing.weights)."""
    if options.weights == "unbiased":
        return vis
    if options.weights == "paper":
        return candidate
    return selected


def mis_weight(on, g, denom) -> mi.Float:
    """w_k = g_k / sum_j D_j g_j p_sel(j -> k) V_j on the lanes ``on`` (k in S), else 0."""
    return dr.select(on, g / denom, 0.0)


# 4. The shared vertex (one lane per prefix) --------------------------------


def vertex_samples_of(sampler, samples: NativeSamples, lanes, patterns):
    """(u_member, u_lobe, u_bounce, u_light) of the shared vertex of the lanes
    ``lanes`` (None: all).  The sampler's dimensions are drawn for all the
    chunk's lanes, used or not (the suffix's dimensions come after these)."""
    drawn = (sampler.next_1d(), sampler.next_1d(), sampler.next_2d(), sampler.next_2d())
    vertex = samples.vertex(lanes)
    if vertex is not None:
        # The pixel's own sequence, jointly with its film point
        # (mvpt.integrators.sobol): the parts of a pixel that the shift cuts
        # out are well spread over the light and the lobe too.
        u = [vertex.member, vertex.lobe, vertex.bounce, vertex.light]
    elif lanes is None:
        u = list(drawn)
    else:  # the sampler's, gathered
        u = [dr.gather(type(x), x, lanes) for x in drawn]
    if patterns is not None:
        # One pattern per pass for every pixel, the views on consecutive
        # segments of one sequence (mvpt.integrators.view_patterns).
        observer, sample = samples.observer, samples.sample
        if lanes is not None:
            observer = dr.gather(mi.UInt32, observer, lanes)
            sample = dr.gather(mi.UInt32, sample, lanes)
        u[2] = patterns.point(BOUNCE, observer, sample)
        u[3] = patterns.point(LIGHT, observer, sample)
    return tuple(u)


@dataclass
class SharedVertex:
    """The bounce and the light sample at y, and the view-free lobe's values.

    A lobe that depends on the view direction only through the sign of
    cos(theta_i) (``view_free``, diffuse, twosided diffuse) is evaluated once
    per prefix with wi = s n, s = ``side`` the sign of the native view's
    cos(theta_i): f_k(w) = f_sn(w) for every member k with the same sign
    (the others, and other lobes, evaluate their own)."""

    bsdf: mi.BSDFPtr  # y's BSDF
    bs: mi.BSDFSample3f  # w_o ~ f_m (local)
    ds: mi.DirectionSample3f  # the light sample
    em_weight: mi.Spectrum  # Le G / p_L
    active_em: mi.Bool
    wo_light: mi.Vector3f  # w_L (local)
    view_free: mi.Bool
    side: mi.Float  # s = sign of cos(theta_i) of the native view at y
    f_n_bounce: mi.Spectrum
    pdf_n_bounce: mi.Float
    f_n_light: mi.Spectrum
    pdf_n_light: mi.Float


def sample_shared_vertex(scene, path, materials, si, wi_m, active, u_lobe, u_bounce, u_light):
    """w_o from member m's lobe (view direction ``wi_m``), one light sample
    (smooth lobes, paths longer than one segment), and f_n, pdf_n at both."""
    ctx = mi.BSDFContext()
    si_m = mi.SurfaceInteraction3f(si)
    si_m.wi = wi_m
    bsdf = si.bsdf()
    bs, _ = bsdf.sample(ctx, si_m, u_lobe, u_bounce, active)
    active_em = active & (path.max_depth > 1) & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
    ds, em_weight = scene.sample_emitter_direction(si, u_light, True, active_em)
    active_em &= ds.pdf != 0.0
    wo_light = si.to_local(ds.d)
    view_free = materials.view_free(si, active)
    side = dr.select(mi.Frame3f.cos_theta(si.wi) < 0, -1.0, 1.0)
    si_n = mi.SurfaceInteraction3f(si)
    si_n.wi = mi.Vector3f(0.0, 0.0, side)
    f_n_bounce, pdf_n_bounce = bsdf.eval_pdf(ctx, si_n, bs.wo, view_free)
    f_n_light, pdf_n_light = bsdf.eval_pdf(ctx, si_n, wo_light, view_free & active_em)
    return SharedVertex(
        bsdf, bs, ds, em_weight, active_em, wo_light, view_free, side,
        f_n_bounce, pdf_n_bounce, f_n_light, pdf_n_light,
    )  # fmt: skip


def takes_view_free_value(view_free, side, wi_k) -> mi.Bool:
    """Whether member k (view direction ``wi_k``) takes the prefix's one
    view-free value: a view-free lobe seen from the native view's side."""
    return view_free & (mi.Frame3f.cos_theta(wi_k) * side > 0)


@dataclass
class OwnLobe:
    """f_k(w_o) and f_k(w_L) of member k where it evaluates its own lobe, kept
    from the evaluation of its pdfs (:func:`member_pdfs` with ``values``)."""

    f_bounce: mi.Spectrum
    f_light: mi.Spectrum


def member_pdfs(v: SharedVertex, si, wi_k, on_k, values: bool = False):
    """pdf_k(w_o) and pdf_k(w_L) of member k (view direction ``wi_k``), 0 where
    k does not receive the prefix (``on_k``): the terms of p_mix.  View-free
    lobes take pdf_n from the native's side; the others evaluate k's lobe,
    with ``values`` its f_k at both directions too (one ``eval_pdf`` each, an
    :class:`OwnLobe` returned third: the splat then evaluates nothing again)."""
    ctx = mi.BSDFContext()
    si_k = mi.SurfaceInteraction3f(si)
    si_k.wi = wi_k
    bsdf = v.bsdf
    front = takes_view_free_value(v.view_free, v.side, wi_k)
    own = on_k & ~front
    own_light = own & v.active_em
    if values:
        f_bounce, pdf_own = bsdf.eval_pdf(ctx, si_k, v.bs.wo, own)
        f_light, pdf_light_own = bsdf.eval_pdf(ctx, si_k, v.wo_light, own_light)
    else:
        pdf_own = bsdf.pdf(ctx, si_k, v.bs.wo, own)
        pdf_light_own = bsdf.pdf(ctx, si_k, v.wo_light, own_light)
    pdf = dr.select(front, v.pdf_n_bounce, pdf_own)
    pdf_light = dr.select(front, v.pdf_n_light, pdf_light_own)
    pdfs = dr.select(on_k, pdf, 0.0), dr.select(on_k & v.active_em, pdf_light, 0.0)
    return (*pdfs, OwnLobe(f_bounce, f_light)) if values else pdfs


def mixture(v: SharedVertex, active, sum_bounce, sum_light, n_sel):
    """p_mix(w_o) = sum_S pdf_k(w_o) / n_S (0 where no direction was sampled),
    p_mix(w_L), and the light sample's Le G / p_L * w_L with the power heuristic
    w_L = p_L^2 / (p_L^2 + p_mix(w_L)^2) (1 for delta lights)."""
    n = mi.Float(n_sel)
    p_mix = dr.select(active & (v.bs.pdf > 0), sum_bounce / n, 0.0)
    w_light = dr.select(v.ds.delta, 1.0, power_heuristic(v.ds.pdf, sum_light / n))
    return p_mix, v.em_weight * w_light


def continue_path(
    scene, sampler, path, ray, si, shareable, wo, p_mix, first_vertex, first_emission=None
):  # fmt: skip
    """The suffix, one lane per native sample: shareable prefixes continue
    from y along the mixture sample ``wo`` (local, pdf ``p_mix``, 0 where none
    was sampled), the others are ordinary paths from their camera ray
    (``first_emission``: RenderContext.first_emission of their film points)."""
    bounce_ray = si.spawn_ray(si.to_world(wo))
    go = ~shareable | ((path.max_depth > 1) & (p_mix > 0))
    return trace_path(
        scene,
        sampler,
        dr.select(shareable, bounce_ray, mi.Ray3f(ray)),
        path,
        active=go,
        depth=dr.select(shareable, mi.UInt32(1), mi.UInt32(0)),
        prev_si=dr.select(shareable, si, dr.zeros(mi.SurfaceInteraction3f)),
        prev_pdf=dr.select(shareable, p_mix, 1.0),
        prev_delta=~shareable,
        first_vertex=first_vertex,
        first_emission=first_emission,
    )


def view_free_radiance(v: SharedVertex, light, p_mix, L_i) -> mi.Spectrum:
    """f_n(w_L) Le G / p_L w_L + f_n(w_o) L_i / p_mix: what a shared vertex on
    a view-free lobe sends every member in front of it (one value per prefix).
    Where the bounce failed (p_mix = 0) the indirect term is 0, not 0 / 0."""
    direct = dr.select(v.active_em, v.f_n_light * light, 0.0)
    return direct + dr.select(p_mix > 0, v.f_n_bounce * L_i / p_mix, 0.0)


# 5. Splat ------------------------------------------------------------------


def own_lobes(si_k, on, em_on, wo, wo_light, L_i, light, p_mix, values=None) -> mi.Spectrum:
    """f_k(w_L) Le G / p_L w_L + f_k(w_o) L_i / p_mix on the lanes ``on`` whose
    member k evaluates its own lobe (not view-free): ``si_k`` with wi towards
    k, the prefix's values per lane (``light`` = Le G / p_L w_L); ``values``:
    f_k at both directions already evaluated (an :class:`OwnLobe`)."""
    if values is None:
        ctx = mi.BSDFContext()
        bsdf_k = si_k.bsdf()
        f_bounce = bsdf_k.eval(ctx, si_k, wo, on)
        f_light = bsdf_k.eval(ctx, si_k, wo_light, em_on)
    else:
        f_bounce, f_light = values.f_bounce, values.f_light
    # Where the bounce failed (p_mix = 0) the indirect term is 0, not 0 / 0:
    # a NaN would drop the whole contribution, its light sample and emission too.
    indirect = dr.select(p_mix > 0, f_bounce * L_i / p_mix, 0.0)
    return dr.select(em_on, f_light * light, 0.0) + dr.select(on, indirect, 0.0)


@dataclass
class SharedSplat:
    """What every member of a prefix is sent: the shared vertex ``v``, p_mix,
    ``light`` = Le G / p_L w_L, ``free`` (:func:`view_free_radiance`) on the
    shared vertex's lanes; L_i and ``on_emitter`` on the chunk's lanes."""

    lanes: Lanes
    v: SharedVertex
    p_mix: mi.Float
    light: mi.Spectrum
    free: mi.Spectrum
    L_i: mi.Spectrum
    on_emitter: mi.Bool


def splat_member(
    scene, materials, film, step, k, sh: PairShift, on, weight, shared, values=None,
    point_density=None, emission_map=None,
):  # fmt: skip
    """Splat w_k (Le_k + f_k(w_L) Le G / p_L w_L + f_k(w_o) L_i / p_mix) into
    k's film at x_k on the lanes ``on`` (k in S).  ``shared``: the prefix's
    values (:class:`SharedSplat`).  View-free lobes take the prefix's one
    value where k is in front of y; the others evaluate k's own lobe, or take
    ``values`` (:class:`OwnLobe`, from :func:`member_pdfs`); ``point_density``:
    the chunk's ``extra_map`` (Film.splat); ``emission_map``: RenderContext's."""
    s, lanes = shared, shared.lanes
    free_k = mi.Bool(True) if materials.all_view_free else lanes.of_vertex(mi.Bool, s.v.view_free)
    side = lanes.of_vertex(mi.Float, s.v.side, on)
    front = on & takes_view_free_value(free_k, side, sh.si.wi)
    radiance = dr.select(front, lanes.of_vertex(mi.Spectrum, s.free, front), 0.0)
    # (All one-sided diffuse: a member behind the lobe gets f_k = 0, nothing to add.)
    if not materials.all_view_free:
        own = on & ~front
        em_own = own & lanes.of_vertex(mi.Bool, s.v.active_em, own)
        radiance += own_lobes(
            sh.si,
            own,
            em_own,
            lanes.of_vertex(mi.Vector3f, s.v.bs.wo, own),
            lanes.of_vertex(mi.Vector3f, s.v.wo_light, em_own),
            lanes.of_chunk(mi.Spectrum, s.L_i, own),
            lanes.of_vertex(mi.Spectrum, s.light, em_own),
            lanes.of_vertex(mi.Float, s.p_mix, own),
            values,
        )
    # Emission of y towards k, but where k's pixel at x_k has the emission seen
    # directly estimated on its own (mvpt.integrators.seen_emission).
    emitter_on = on & lanes.of_chunk(mi.Bool, s.on_emitter)
    emission = sh.si.emitter(scene, emitter_on).eval(sh.si, emitter_on)
    if emission_map is not None:
        emission *= film.pixel_value(emission_map, k, sh.film, emitter_on)
    radiance += emission
    splat(film, step, k, sh.film, radiance, weight, on, point_density)


def splat_native(film, step, samples: NativeSamples, L, active=True, point_density=None) -> None:
    """An unshared prefix's path into its own pixel, with 1 / D_l (D_l: its
    pixel's native density times the filter's cover of x_l)."""
    density = samples.density * film.coverage(samples.observer, samples.film)
    splat(film, step, samples.observer, samples.film, L, 1.0 / density, active, point_density)


# Statistics ------------------------------------------------------------------


def count_stats(
    stats, step, samples, P, M, Q, shareable, passed, seen, kept, shared, outside, culled=0
):
    """Paths, rays, shareable paths and contributions of a chunk: ``passed``,
    ``seen``, ``kept``: the shifts to other observers that passed the cheap
    tests, were visible, were kept by the roulette; ``shared``: the film
    splats of its shared contributions; ``outside``: how many of them went to
    closed shutters (motion passes); ``culled``: the shifts the staged
    layout's view table left out (they fail the cheap tests)."""

    def add(key, value):
        stats[key] = stats.get(key, 0) + value

    add("paths", P)
    add("camera_rays", P)
    add("shareable_paths", Q)
    add("candidate_shifts", Q * (M - 1))
    add("culled_shifts", culled)
    add("passed_cheap_tests", passed)
    add("visibility_rays", passed)
    add("visible", seen)
    add("kept_by_roulette", kept)
    # (Unshareable prefixes reach their own group; the others, each selected group.)
    add("contributions", shared)
    if step is None:  # one contribution each: the P - Q prefixes not shared
        add("contributions", P - Q)
        return
    unshared = dr.full(mi.Bool, True, P) if shareable is None else ~shareable
    add("contributions", contributions(step, samples.observer, unshared))
    add("shared_outside_shutter", outside + outside_shutter(step, samples.observer, unshared))
