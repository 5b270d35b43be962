"""The multi-view method: one path per native sample, shared with every observer that can use it.

Per chunk of P native samples (prefixes) and its M member observers (all K
observers of a static scene; the ones open at the chunk's time in motion
passes), ``Q * M`` pair lanes for the Q prefixes whose hit is shareable:

1. prefix (P lanes): native observer l, film point, lens sample u; primary
   ray; hit y; is y shareable (:mod:`mvpt.sharing.materials`)?  The Q
   shareable ones are gathered (compacted): camera rays that miss and
   unshared surfaces get no pair lanes (cornell-box grid:5x5:0.05, where 10 %
   of the prefixes miss, 256x256, 8 spp: 28.7-29.6 s -> 26.9-27.7 s a render;
   grid:3x3, 32 spp: 31.1 -> 27.5 s; the images the same);
2. shift + cheap tests (pair lanes, :mod:`mvpt.sharing.shift`), film
   densities g_k, and one shadow ray per candidate (visibility V_k);
3. selection (pair lanes): one Russian roulette on p_mat (paper eqs. 15-17;
   times p_jac, eq. 13, with ``jacobian_selection``) decides the set S of
   observers that receive the path (l always);
4. MIS denominators (pair lanes, :mod:`mvpt.sharing.weights`);
5. the shared vertex (Q lanes): the bounce is sampled from the uniform mixture
   of the lobes of S (pick one member, sample its lobe; pdf = mean of the
   members' pdfs, paper eq. 18); one light sample, MIS-weighted against the
   mixture; the rest of the path by :func:`~mvpt.integrators.pathcore.trace_path`;
   prefixes whose y is not shareable continue there from the camera ray;
6. splat (pair lanes): each k in S gets
   ``g_k / denom_k * (Le_k + f_k(w_L) Le G / p_L * w_L + f_k(w_o) / p_mix(w_o) * L_i)``.

Sharing off (``share = False``) makes every y unshareable: the estimator is
then the independent method exactly.

This is the staged layout, for large rigs: each stage's kernels do not grow
with M.  Rigs of up to ``MultiviewSettings.fused_max_members`` observers run
the same estimator in one kernel per chunk (:mod:`mvpt.integrators.fused`),
from the step functions below that both layouts share.
"""

from __future__ import annotations

import time

import drjit as dr
import mitsuba as mi

from ..job import MultiviewSettings
from ..sharing.materials import GLOSSY, NONE
from ..sharing.selection import lobe_peak, p_jacobian, p_material
from ..sharing.shift import shift_to_observers, visible
from ..sharing.weights import denominators
from .context import Chunk, RenderContext
from .pathcore import power_heuristic, trace_path
from .sobol import VertexSamples
from .timing import contributions, outside_shutter, splat
from .view_patterns import BOUNCE, LIGHT
from .wavefront import NativeSamples

STAT_KEYS = (
    "paths",
    "shareable_paths",
    "candidate_shifts",
    "passed_cheap_tests",
    "visible",
    "kept_by_roulette",
    "contributions",
    "camera_rays",
    "visibility_rays",
)
#: Seconds per stage; "fused": the chunks of mvpt.integrators.fused, one kernel each.
TIME_KEYS = ("prefix", "visibility", "selection", "suffix", "splat", "fused")


def _add(stats: dict, key: str, value) -> None:
    stats[key] = stats.get(key, 0) + value


def _count(mask) -> int:
    return int(dr.count(mask)[0]) if dr.width(mask) else 0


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


def render_chunk(ctx: RenderContext, chunk: Chunk) -> None:
    """Trace one chunk of shared paths and splat every contribution.

    ``density_map`` holds the native density n(p) / n_ref of every global
    pixel for adaptive passes (None: uniform, D = 1).  ``step`` (motion
    passes): the time of this chunk, who is open, the time weights.
    ``members``: the observers that share paths here (all, or those open at t).
    ``patterns`` (uniform passes): the shared vertex's bounce and light samples
    from one pattern per pass (:mod:`mvpt.integrators.view_patterns`), else the sampler's.
    """
    scene, cameras, path, stats = ctx.scene, ctx.cameras, ctx.path, ctx.stats
    options, materials = ctx.options, ctx.materials
    film, sampler, samples, seed = chunk.film, chunk.sampler, chunk.samples, chunk.seed
    members, density_map = chunk.members, chunk.density_map
    step, patterns = chunk.step, chunk.patterns
    M = members.count
    P = samples.count
    # p_mat = 1 on diffuse surfaces: skip its BSDF evaluations in diffuse scenes.
    use_material = options.material_selection and materials.has_glossy
    timer = Timer(stats)
    ctx = mi.BSDFContext()

    # 1. Prefix ------------------------------------------------------------
    ray, si, mat_mode, alpha, shareable, on_emitter = trace_prefix(
        scene, cameras, samples, step, materials, options, M
    )
    # Pair lanes for the Q shareable prefixes only, gathered (``_q``): camera
    # rays that miss and unshared surfaces are ordinary paths, with no pair lanes.
    # (Everything the prefix kernel computes is evaluated first, the native
    # samples included: compressing the mask alone evaluated it in a kernel of
    # its own and traced the primary rays twice, 0.26 of 5.1 s on stereo at
    # 256x256, 32 spp; and each lazy array a later stage gathers from was
    # recomputed in a kernel of its own.)
    dr.eval(
        si, mat_mode, alpha, shareable, on_emitter, samples.observer, samples.film, samples.lens
    )
    q_index = dr.compress(shareable)
    Q = dr.width(q_index)
    timer.lap("prefix", si, mat_mode, alpha, shareable, on_emitter, q_index)
    if Q == 0:
        L = trace_path(scene, sampler, ray, path, mi.Bool(True), first_vertex=samples.vertex())
        native_density = samples.density * film.coverage(samples.observer, samples.film)
        splat(film, step, samples.observer, samples.film, L, 1.0 / native_density)
        timer.lap("suffix", film.data, film.weight_sum, film.nonfinite)
        count_stats(stats, step, samples, P, M, 0, None, 0, 0)
        return
    si_q = dr.gather(mi.SurfaceInteraction3f, si, q_index)

    # 2. Shift, cheap tests, visibility (pair lanes) ------------------------
    pairs, k, sh = shift_to_observers(
        cameras, si, samples.observer, samples.film, samples.lens, members, q_index
    )
    p = pairs.p
    # Pair-lane values of the prefix are gathered from the chunk's arrays
    # (``_p`` = lane of the pair's prefix among the chunk's P), not from the
    # ``_q`` copies: a gather from a gathered array takes a kernel per array.
    lane_p = sh.lane
    mode_k = dr.gather(mi.UInt32, mat_mode, lane_p)
    alpha_k = dr.gather(mi.Float, alpha, lane_p)
    shared_pair = sh.candidate & ~sh.native
    vis = sh.native | (shared_pair & visible(scene, sh, shared_pair))
    # rho_k(w_k): k's own lobe at its peak, for the material selection.
    glossy = sh.candidate & (mode_k >= GLOSSY)
    rho_kk = (
        sh.si.bsdf().pdf(ctx, sh.si, lobe_peak(sh.si.wi), glossy) if use_material else mi.Float(1)
    )
    wi = mi.Vector3f(sh.si.wi)
    # D_k: native density of the pixel of k that y lands in (exact in the weights).
    if density_map is None:
        # Uniform passes: a literal, not a stored array (motion: the step's spp).
        density = mi.Float(1.0 if step is None else step.spp)
    else:
        pix_k, _ = film.pixel_index(k, sh.film)
        density = dr.gather(mi.Float, density_map, pix_k, sh.candidate)
        density = dr.select(sh.native, dr.gather(mi.Float, samples.density, lane_p), density)
    # Tent observers: the native density at x_k also holds the filter's cover(x_k).
    density = density * film.coverage(k, sh.film)
    timer.lap("visibility", vis, sh.g, wi, rho_kk, sh.film, sh.candidate, density)

    # 3. Selection: one roulette on p_sel(l -> k) = p_jac * p_mat -----------
    l_e = pairs.index(
        p, dr.gather(mi.UInt32, members.slot, dr.gather(mi.UInt32, samples.observer, lane_p))
    )
    p_sel = mi.Float(1.0)
    if options.jacobian_selection:
        p_sel *= p_jacobian(dr.gather(mi.Float, sh.g, l_e), sh.g)
    if use_material:
        w_l = lobe_peak(dr.gather(mi.Vector3f, wi, l_e))
        rho_l = sh.si.bsdf().pdf(ctx, sh.si, w_l, glossy & ~sh.native)
        p_sel *= p_material(rho_l, rho_kk, alpha_k, mode_k)
    rng = mi.PCG32(
        size=Q * M,
        initstate=dr.opaque(mi.UInt64, seed),
        initseq=mi.UInt64(dr.arange(mi.UInt32, Q * M)),
    )
    selected = sh.native | (vis & ~sh.native & (rng.next_float32() < p_sel))

    # 4. MIS denominators ---------------------------------------------------
    eligible = eligible_observers(options, vis, sh.candidate, selected)
    on = selected  # k receives a shared contribution (every prefix here is shareable)
    dr.eval(eligible, selected)
    denom = denominators(
        pairs,
        si_q,
        sh.g,
        density,
        wi,
        eligible,
        rho_kk,
        mode_k,
        alpha_k,
        options.jacobian_selection,
        use_material,
        on,
    )
    weight = dr.select(on, sh.g / denom, 0.0)
    timer.lap("selection", weight, selected)

    # 5. Shared vertex: member choice, mixture bounce, NEE (Q lanes) ---------
    u_member, u_lobe, u_bounce, u_light = vertex_samples_of(sampler, samples, q_index, patterns)
    n_sel, member = pairs.choose(selected, u_member)
    si_m = mi.SurfaceInteraction3f(si_q)
    si_m.wi = dr.gather(mi.Vector3f, wi, pairs.index(dr.arange(mi.UInt32, Q), member))
    bsdf = si_q.bsdf()
    bs, _ = bsdf.sample(ctx, si_m, u_lobe, u_bounce, True)
    depth_ok = path.max_depth > 1
    active_em = depth_ok & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
    ds, em_weight = scene.sample_emitter_direction(si_q, u_light, True, active_em)
    active_em &= ds.pdf != 0.0
    wo_light = si_q.to_local(ds.d)

    # Members' lobes at the two shared directions.  A lobe that depends on the
    # view direction only through cos(theta_i) > 0 (diffuse) is evaluated once
    # per prefix, with wi = n: f_k(w) = f_n(w) [cos theta_i,k > 0]; the others
    # once per member.  The mixture pdfs are summed over the members in one
    # loop on Q lanes, and the members' values are left to the splat's kernel:
    # no pair-lane array is stored here.  (Storing f and pdf of both directions
    # per pair lane took 1.4 of 10 s on grid:5x5:0.05 at 256x256, 4 spp; without
    # them the suffix stage is 20 % shorter against the visibility stage, the
    # splat 8 % longer: about 4 % in all, the images equal to 1e-6.)
    view_free = materials.view_free(si_q, True)
    si_n = mi.SurfaceInteraction3f(si_q)
    si_n.wi = mi.Vector3f(0.0, 0.0, 1.0)
    f_n_bounce, pdf_n_bounce = bsdf.eval_pdf(ctx, si_n, bs.wo, view_free)
    f_n_light, pdf_n_light = bsdf.eval_pdf(ctx, si_n, wo_light, view_free & active_em)
    sum_bounce, sum_light = mixture_sums(
        pairs, si_q, wi, on, active_em, view_free, bs.wo, wo_light, pdf_n_bounce, pdf_n_light
    )
    p_mix = sum_bounce / mi.Float(n_sel)
    p_mix_light = sum_light / mi.Float(n_sel)
    # (One kernel for the whole shared vertex, what the splat gathers included:
    # split in three, 0.1 of 4.6 s on stereo, 256x256, 32 spp.)
    dr.eval(
        bs, ds, em_weight, active_em, member, f_n_bounce, f_n_light, p_mix, p_mix_light,
        wo_light, view_free,
    )  # fmt: skip

    # The suffix (P lanes): the shared vertex's values scattered to the chunk's lanes.
    wo_p = dr.zeros(mi.Vector3f, P)
    dr.scatter(wo_p, bs.wo, q_index)
    p_mix_p = dr.zeros(mi.Float, P)
    dr.scatter(p_mix_p, dr.select(bs.pdf > 0, p_mix, 0.0), q_index)
    first_vertex = unshared_vertex(samples, shareable)
    L_i = continue_path(scene, sampler, path, ray, si, shareable, wo_p, p_mix_p, first_vertex)
    w_light = dr.select(ds.delta, 1.0, power_heuristic(ds.pdf, p_mix_light))
    light_q = em_weight * w_light  # Le G / p_L * w_L of the shared light sample
    timer.lap("suffix", L_i, light_q)

    # 6. Splat --------------------------------------------------------------
    native_density = samples.density * film.coverage(samples.observer, samples.film)
    splat(film, step, samples.observer, samples.film, L_i, 1.0 / native_density, ~shareable)
    # The members' BSDF values (f cos) at the two shared directions (see step 5).
    # View-free lobes (diffuse): every member in front of y gets the same
    # value, f_n(w_L) Le G / p_L w_L + f_n(w_o) L_i / p_mix, formed once per
    # prefix (Q lanes) and gathered; the others evaluate their own lobe.
    # (grid:5x5:0.05, 256x256, 4 spp, two renders: splat kernels 9.8-10.2 s
    # with the five factors gathered per pair lane, 8.9-9.1 s so, with atomic
    # splats; expanded, 4.3 s, and 3.6 s with the own-lobe code left out where
    # every shareable lobe is view-free.)
    em_on = on & dr.gather(mi.Bool, active_em, p)
    L_i_q = dr.gather(mi.Spectrum, L_i, q_index)
    free_q = view_free_radiance(active_em, f_n_light, light_q, p_mix, f_n_bounce, L_i_q)
    free_k = mi.Bool(True) if materials.all_view_free else dr.gather(mi.Bool, view_free, p)
    front_k = on & free_k & (mi.Frame3f.cos_theta(wi) > 0)
    radiance = dr.select(front_k, dr.gather(mi.Spectrum, free_q, p, front_k), 0.0)
    if not materials.all_view_free:
        own, em_own = on & ~free_k, em_on & ~free_k
        radiance += own_lobes(
            sh.si,
            own,
            em_own,
            dr.gather(mi.Vector3f, bs.wo, p, own),
            dr.gather(mi.Vector3f, wo_light, p, em_own),
            dr.gather(mi.Spectrum, L_i, lane_p, own),
            dr.gather(mi.Spectrum, light_q, p, em_own),
            dr.gather(mi.Float, p_mix, p, own),
        )
    # Emission of y towards k (only where y is on an emitter: one shape lookup
    # per prefix), unless the emission seen directly is estimated on its own.
    if path.emission_seen_directly:
        emitter_on = on & dr.gather(mi.Bool, on_emitter, lane_p)
        radiance += sh.si.emitter(scene, emitter_on).eval(sh.si, emitter_on)
    splat(film, step, k, sh.film, radiance, weight, on)
    # The statistics' masks in the splat's kernel (each left to its own count
    # took a kernel: 1.5 % of a stereo render).
    visible_shared, kept = vis & ~sh.native, selected & ~sh.native
    timer.lap(
        "splat", film.data, film.weight_sum, film.nonfinite, shared_pair, visible_shared, kept
    )

    passed = _count(shared_pair)
    _add(stats, "passed_cheap_tests", passed)
    _add(stats, "visibility_rays", passed)
    _add(stats, "visible", _count(visible_shared))
    _add(stats, "kept_by_roulette", _count(kept))
    outside = 0 if step is None else outside_shutter(step, k, on)
    count_stats(stats, step, samples, P, M, Q, shareable, contributions(step, k, on), outside)


def trace_prefix(scene, cameras, samples, step, materials, options, M: int):
    """The camera ray of every native sample, its hit y, y's material mode and
    alpha, whether y is shared (``shareable``) and whether it is on an emitter."""
    ray = cameras.sample_ray(
        samples.observer, samples.film, samples.lens, 0.0 if step is None else step.t
    )
    si = scene.ray_intersect(ray, mi.RayFlags.All, coherent=True)
    mat_mode, alpha = materials.lookup(si, True)
    shareable = si.is_valid() & (mat_mode != NONE)
    if not options.share or M == 1:
        shareable &= False
    on_emitter = si.emitter(scene) != None  # noqa: E711 (Dr.Jit pointer comparison)
    if not options.share_emitters:
        shareable &= ~on_emitter
    return ray, si, mat_mode, alpha, shareable, on_emitter


def eligible_observers(options: MultiviewSettings, vis, candidate, selected) -> mi.Bool:
    """The members j whose term D_j g_j p_sel(j -> k) enters the denominators:
    those that could have produced the prefix (unbiased), or the study
    variants' approximations (mvpt.sharing.weights)."""
    if options.weights == "unbiased":
        return vis
    if options.weights == "paper":
        return candidate
    return selected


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
        # (view_patterns on) One pattern per pass for every pixel, the views on
        # consecutive segments of one sequence: a pixel's own samples and those
        # the other views send it are stratified together (cornell-box
        # stereo:0.065, 256x256, 20 s, two seeds: per-pixel variance 1.58e-5 ->
        # 1.30e-5 at equal spp; errors correlated between pixels).
        observer, sample = samples.observer, samples.sample
        if lanes is not None:
            observer = dr.gather(mi.UInt32, observer, lanes)
            sample = dr.gather(mi.UInt32, sample, lanes)
        u[2] = patterns.point(BOUNCE, observer, sample)
        u[3] = patterns.point(LIGHT, observer, sample)
    return tuple(u)


def continue_path(scene, sampler, path, ray, si, shareable, wo, p_mix, first_vertex):
    """The suffix, one lane per native sample: shareable prefixes continue
    from y along the mixture sample ``wo`` (local, pdf ``p_mix``, 0 where none
    was sampled), the others are ordinary paths from their camera ray."""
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
    )


def view_free_radiance(active_em, f_n_light, light, p_mix, f_n_bounce, L_i) -> mi.Spectrum:
    """f_n(w_L) Le G / p_L w_L + f_n(w_o) L_i / p_mix: what a shared vertex on
    a view-free lobe sends every member in front of it (one value per prefix).
    Where the bounce failed (p_mix = 0) the indirect term is 0, not 0 / 0."""
    direct = dr.select(active_em, f_n_light * light, 0.0)
    return direct + dr.select(p_mix > 0, f_n_bounce * L_i / p_mix, 0.0)


def member_pdfs(bsdf, si, wi_k, on_k, view_free, active_em, wo, wo_light, pdf_n, pdf_n_light):
    """Member k's BSDF sampling pdfs at the bounce ``wo`` and the light sample
    ``wo_light`` (0 where k does not receive the prefix, ``on_k``), for the
    mixture pdf (paper eq. 18).  View-free lobes take the prefix's own pdf,
    with wi = n, where cos(theta_i,k) > 0; the others evaluate k's lobe."""
    ctx = mi.BSDFContext()
    si_k = mi.SurfaceInteraction3f(si)
    si_k.wi = wi_k
    front = view_free & (mi.Frame3f.cos_theta(wi_k) > 0)
    own = on_k & ~view_free
    pdf = dr.select(front, pdf_n, bsdf.pdf(ctx, si_k, wo, own))
    pdf_light = dr.select(front, pdf_n_light, bsdf.pdf(ctx, si_k, wo_light, own & active_em))
    return dr.select(on_k, pdf, 0.0), dr.select(on_k & active_em, pdf_light, 0.0)


def unshared_vertex(samples: NativeSamples, shareable: mi.Bool) -> VertexSamples | None:
    """The first-vertex samples of the suffix's lanes at depth 0, the unshared
    prefixes (the shareable ones used theirs at y): computed on those lanes
    only and scattered into the chunk's lanes (0 elsewhere).  Computed on
    every lane in the suffix's kernel they took 0.1 of 6.2 s on stereo at
    256x256, 64 spp, where 6 % of the prefixes are unshared."""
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


def own_lobes(si_k, on, em_on, wo, wo_light, L_i, light, p_mix) -> mi.Spectrum:
    """f_k(w_L) Le G / p_L w_L + f_k(w_o) L_i / p_mix on the lanes ``on`` whose
    member k evaluates its own lobe (not view-free): ``si_k`` with wi towards
    k, the prefix's values per lane (``light`` = Le G / p_L w_L)."""
    ctx = mi.BSDFContext()
    bsdf_k = si_k.bsdf()
    f_bounce = bsdf_k.eval(ctx, si_k, wo, on)
    f_light = bsdf_k.eval(ctx, si_k, wo_light, em_on)
    # Where the bounce failed (p_mix = 0: no direction sampled, e.g. below a
    # nearly specular lobe) the indirect term is 0, not 0 / 0: a NaN would drop
    # the whole contribution, its light sample and emission with it (1 % of the
    # weight on cornell-moving-cubes' alpha = 0.001 cube; the weight sums found it).
    indirect = dr.select(p_mix > 0, f_bounce * L_i / p_mix, 0.0)
    return dr.select(em_on, f_light * light, 0.0) + dr.select(on, indirect, 0.0)


def count_stats(stats, step, samples, P, M, Q, shareable, shared: int, outside: int) -> None:
    """Paths, rays, shareable paths and contributions of a chunk (``shared``:
    the film splats of its shared contributions; ``outside``: how many of them
    went to closed shutters, motion passes)."""
    _add(stats, "paths", P)
    _add(stats, "camera_rays", P)
    _add(stats, "shareable_paths", Q)
    _add(stats, "candidate_shifts", Q * (M - 1))
    for key in ("passed_cheap_tests", "visibility_rays", "visible", "kept_by_roulette"):
        stats.setdefault(key, 0)
    # (Unshareable prefixes reach their own group; the others, each selected group.)
    _add(stats, "contributions", shared)
    if step is None:  # one contribution each: the P - Q prefixes not shared
        _add(stats, "contributions", P - Q)
        return
    unshared = dr.full(mi.Bool, True, P) if shareable is None else ~shareable
    _add(stats, "contributions", contributions(step, samples.observer, unshared))
    outside += outside_shutter(step, samples.observer, unshared)
    _add(stats, "shared_outside_shutter", outside)


@dr.syntax
def mixture_sums(pairs, si, wi, on, active_em, view_free, wo, wo_light, pdf_n, pdf_n_light):
    """Per prefix, sum over its members k that receive it (``on``) of k's BSDF
    sampling pdf at the bounce ``wo`` and at the light sample ``wo_light``
    (paper eq. 18 times n_sel): one symbolic loop over the member slots on P
    lanes.  View-free lobes (``view_free``) add the prefix's own pdf, with wi
    = n, where cos(theta_i,k) > 0; the others evaluate k's lobe."""
    bsdf = si.bsdf()
    p = dr.arange(mi.UInt32, pairs.P)
    sum_bounce, sum_light = mi.Float(0.0), mi.Float(0.0)
    i = mi.UInt32(0)
    while dr.hint(i < pairs.M, label="mvpt mixture pdfs"):
        e = pairs.index(p, i)
        on_e = dr.gather(mi.Bool, on, e)
        wi_e = dr.gather(mi.Vector3f, wi, e, on_e)
        pdf, pdf_light = member_pdfs(
            bsdf, si, wi_e, on_e, view_free, active_em, wo, wo_light, pdf_n, pdf_n_light
        )
        sum_bounce += pdf
        sum_light += pdf_light
        i += 1
    return sum_bounce, sum_light
