"""Time: which observers are open when, and the shutter weights (paper section 4.1.2).

A path is traced at one precise time t and shared only among the observers
whose shutter contains t.  Observer k's pixel integral carries the box shutter
weight s_k(t) = 1 / (t1 - t0) on [t0, t1).

A motion pass covers the time range [t_min, t_max] (span Delta) of all
shutters with N_t time steps t_i = t_min + (i + xi_i,p) Delta / N_t, one per
stratum.  The offset of stratum i in the p-th pass of a half film is
xi_i,p = frac(r_i + p g), g = (sqrt 5 - 1) / 2, r_i uniform and independent
per stratum, half and render (:func:`pass_times`): each t_i is uniform on its
stratum (density N_t / Delta there), the strata of a pass are jittered
independently, and across the passes of a half each stratum's offsets follow
the golden-ratio sequence, which leaves at most three gap lengths between any
number of its points: the times are stratified within and across passes.
The two halves (even and odd passes) draw their own r_i: they must stay
independent for the weight-sum control variate (mvpt.film.combine_halves).
(Not one common offset per pass, a regular grid: its times and the film
points of :func:`~mvpt.integrators.wavefront.stratified_offsets` would then
both follow the sample index.)  Each step gives every pixel of every
traced observer ``spp_step`` native samples, so the pass estimate of
observer k's pixel is

    sum_i s_k(t_i) (Delta / N_t) * (estimate of the image at t_i)

and each contribution at t_i is multiplied by the *time weight*
w_k(t_i) = s_k(t_i) Delta / N_t (0 where k is closed).  N_t is chosen so that
every observer gets about ``spp_pass`` native samples per pixel per pass.
In the multi-view weights the time density N_t / Delta is common to all open
observers and cancels; closed observers are neither candidates nor terms of
the denominator: the pair lanes of a step hold its open observers only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import drjit as dr
import mitsuba as mi
import numpy as np

from ..arrays import jit_array
from ..film import Film
from ..observers import Observer


@dataclass
class TimeStep:
    t: float
    open_host: np.ndarray  # (K,) bool
    open: mi.Bool  # (K,) shutter contains t
    #: (K,) bool: who takes part in sharing at t (the open ones; with groups,
    #: one leader per group with an open member).
    shares_host: np.ndarray
    #: (K,) bool: who gets native samples at t (the open ones, or the leaders).
    traced_host: np.ndarray
    weight: mi.Float  # (K,) w_k(t) = s_k(t) * Delta / N_t, 0 where closed
    #: Native samples per pixel of every traced observer at t (the density D).
    spp: int = 1
    #: With groups: receivers[r * K + l] is the r-th receiver of leader l (K:
    #: none), r < R; None: every observer receives its own contributions only.
    receivers: mi.UInt32 | None = None
    R: int = 1
    #: (K,) receivers per observer (1 without groups), host and device, and
    #: how many of them are closed at t (0 but for the broken variant).
    receiver_count_host: np.ndarray | None = None
    receiver_count: mi.UInt32 | None = None
    closed_receivers: mi.UInt32 | None = None


def needs_time(observers: list[Observer], animated: bool) -> bool:
    """Static scene and identical shutters: time plays no part (every path at any t)."""
    return animated or len({(o.t0, o.t1) for o in observers}) > 1


#: The golden ratio's fractional part: the 1D sequence frac(r + p g) leaves
#: gaps of at most three lengths for every count (the three-distance theorem).
GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def pass_times(pass_index: int, shifts: np.ndarray) -> np.ndarray:
    """u_i = (i + frac(r_i + p g)) / N_t, N_t = len(shifts): pass p's times in
    units of the span, from the render's stratum shifts r_i."""
    n_steps = len(shifts)
    offsets = np.mod(shifts + pass_index * GOLDEN, 1.0)
    return (np.arange(n_steps) + offsets) / n_steps


def coincidence_groups(observers: list[Observer]) -> np.ndarray:
    """(K,) group index: observers equal in everything but name and shutter
    (same pose, lens, film and filter, hence the same rays) share a group."""
    keys: dict = {}
    groups = np.empty(len(observers), dtype=np.int64)
    for i, o in enumerate(observers):
        key = replace(o, name="", t0=0.0, t1=0.0)
        groups[i] = keys.setdefault(key, len(keys))
    return groups


def film_streams(observers: list[Observer], groups: np.ndarray | None) -> np.ndarray:
    """(K,) the film-point sequence (stream) of each observer in motion passes:
    its group of coincident observers where two members of a group can be
    open at once (a path then reaches all the open members with one film
    point), else its own.  Where no shutters of a group overlap, every time
    has one open member, and a stream per group would hand each member pieces
    of one sequence scattered over the others' samples."""
    own = np.arange(len(observers))
    if groups is None:
        return own
    for g in np.unique(groups):
        spans = sorted((observers[i].t0, observers[i].t1) for i in np.flatnonzero(groups == g))
        if any(b[0] < a[1] for a, b in zip(spans, spans[1:], strict=False)):
            return groups
    return own


def time_range(observers: list[Observer]) -> tuple[float, float]:
    return min(o.t0 for o in observers), max(o.t1 for o in observers)


def steps_per_pass(observers: list[Observer], spp_pass: int) -> int:
    """N_t so that the shortest shutter still gets about spp_pass samples per pixel."""
    t_min, t_max = time_range(observers)
    span = t_max - t_min
    shortest = min(o.t1 - o.t0 for o in observers)
    if span <= 0 or shortest <= 0:
        return 1
    return max(1, math.ceil(spp_pass * span / shortest))


def time_steps(
    observers: list[Observer],
    n_steps: int,
    rng: np.random.Generator,
    share_any_time: bool = False,
    pass_spp: int = 1,
    groups: np.ndarray | None = None,
    spp_step: int = 1,
    unit_times: np.ndarray | None = None,
) -> list[TimeStep]:
    """Times t_i = t_min + u_i Delta with who is open and the weights; u_i from
    ``unit_times`` (N_t values, u_i uniform on [i, i + 1) / N_t:
    :func:`pass_times`) or jittered strata (i + xi_i) / N_t.

    ``groups`` (:func:`coincidence_groups`): at each step one open member of
    every group, drawn uniformly, is its leader (module docstring).

    The weights are multiplied by ``pass_spp``: the pass then counts as
    ``pass_spp`` samples per pixel (the film divides by the passes' total), so
    passes of different sizes are weighted by their size.

    ``share_any_time`` is the deliberately broken variant for tests: native
    samples still come from the open observers only, but paths are shared with
    (and weighted for) every observer, open or not.
    """
    t_min, t_max = time_range(observers)
    span = t_max - t_min
    t0 = np.array([o.t0 for o in observers])
    t1 = np.array([o.t1 for o in observers])
    length = t1 - t0
    out = []
    if unit_times is None:
        unit_times = (np.arange(n_steps) + rng.random(n_steps)) / n_steps
    for i in range(n_steps):
        t = t_min + unit_times[i] * span if span > 0 else t_min
        if span > 0:
            is_open = (t0 <= t) & (t < t1)
            weight = np.where(is_open, span / n_steps / np.where(length > 0, length, 1.0), 0.0)
        else:  # every shutter is the same instant: a delta in time, weight 1
            is_open = np.ones(len(observers), dtype=bool)
            weight = np.ones(len(observers))
        shares = is_open
        if share_any_time:
            weight = np.full(len(observers), span / n_steps) / np.where(length > 0, length, 1.0)
            shares = np.ones(len(observers), dtype=bool)
        step = TimeStep(
            t=float(t),
            open_host=is_open,
            open=jit_array(mi.Bool, is_open),
            shares_host=shares,
            traced_host=is_open,
            weight=jit_array(mi.Float, weight * pass_spp),
            spp=spp_step,
        )
        if groups is not None:
            _add_leaders(step, groups, rng)
        out.append(step)
    return out


def traced_pixels_per_step(
    observers: list[Observer], groups: np.ndarray | None, pixels: np.ndarray
) -> float:
    """Mean over t of the pixels traced at t: those of the open observers, or
    (with groups) of one open member per group; from 256 evenly spread times."""
    t_min, t_max = time_range(observers)
    t0 = np.array([o.t0 for o in observers])
    t1 = np.array([o.t1 for o in observers])
    if groups is None:
        groups = np.arange(len(observers))
    total = 0.0
    times = t_min + (np.arange(256) + 0.5) / 256 * (t_max - t_min)
    for t in times:
        is_open = (t0 <= t) & (t < t1) if t_max > t_min else np.ones(len(observers), bool)
        for g in np.unique(groups[is_open]):
            total += pixels[np.flatnonzero(groups == g)[0]]
    return total / len(times)


def _add_leaders(step: TimeStep, groups: np.ndarray, rng: np.random.Generator) -> None:
    """Per group: a leader drawn among its open members (traced at t) and its
    receivers, the group's members that share at t (the open ones; all of
    them for the broken ``share_any_time``).  A group with no open member
    has no native samples; where it still shares (broken variant only) its
    first sharing member leads it as a receiver only."""
    K = len(groups)
    traced = np.zeros(K, dtype=bool)
    leads = np.zeros(K, dtype=bool)
    lists: dict[int, np.ndarray] = {}
    for g in np.unique(groups):
        members = np.flatnonzero(groups == g)
        sharing = members[step.shares_host[members]]
        if sharing.size == 0:
            continue
        open_members = members[step.open_host[members]]
        if open_members.size:
            leader = int(open_members[rng.integers(open_members.size)])
            traced[leader] = True
        else:
            leader = int(sharing[0])
        leads[leader] = True
        lists[leader] = sharing
    R = max((len(v) for v in lists.values()), default=1)
    table = np.full((R, K), K, dtype=np.uint32)
    count = np.ones(K, dtype=np.uint32)
    closed = np.zeros(K, dtype=np.uint32)
    for leader, members in lists.items():
        table[: len(members), leader] = members
        count[leader] = len(members)
        closed[leader] = int((~step.open_host[members]).sum())
    step.shares_host, step.traced_host = leads, traced
    step.receivers, step.R = jit_array(mi.UInt32, table), R
    step.receiver_count_host, step.receiver_count = count, jit_array(mi.UInt32, count)
    step.closed_receivers = jit_array(mi.UInt32, closed)


def splat(
    film: Film,
    step: TimeStep | None,
    k: mi.UInt32,
    film_point: mi.Point2f,
    radiance: mi.Spectrum,
    weight,
    active=True,
    point_density: mi.Float | None = None,
) -> None:
    """Splat a contribution for observer k at ``step``'s time: times the time
    weight w_k(t); with groups, into every receiver r of k's group, each time
    with its own w_r(t) (identical cameras: the same film point).  Static
    passes (``step`` None) splat as they are, over ``point_density`` where
    given (their extra paths, Film.splat)."""
    if step is None:
        film.splat(k, film_point, radiance, weight, active, point_density=point_density)
        return
    if step.receivers is None:
        film.splat(k, film_point, radiance, weight * dr.gather(mi.Float, step.weight, k), active)
        return
    K = dr.width(step.weight)
    active = mi.Bool(active)
    for r in range(step.R):  # R <= the largest group: a few scatters in one kernel
        k_r = dr.gather(mi.UInt32, step.receivers, r * K + k)
        ok = k_r < K
        k_r = dr.select(ok, k_r, k)
        w_r = weight * dr.gather(mi.Float, step.weight, k_r)
        film.splat(k_r, film_point, radiance, w_r, active & ok)


def _total(values: mi.UInt32) -> int:
    n = dr.sum(values)
    return int(n[0]) if dr.width(n) else 0


def splats_per_lane(step: TimeStep | None, k: mi.UInt32, active: mi.Bool) -> mi.UInt32:
    """How many film splats each active contribution for observer k makes."""
    if step is None or step.receiver_count is None:
        return mi.UInt32(active)
    return dr.select(active, dr.gather(mi.UInt32, step.receiver_count, k), 0)


def closed_per_lane(step: TimeStep, k: mi.UInt32, active: mi.Bool) -> mi.UInt32:
    """How many of those splats land in a film whose shutter is closed at t
    (must be 0; only the broken ``share_any_time`` variant makes any)."""
    if step.closed_receivers is None:
        return mi.UInt32(active & ~dr.gather(mi.Bool, step.open, k))
    return dr.select(active, dr.gather(mi.UInt32, step.closed_receivers, k), 0)


def contributions(step: TimeStep | None, k: mi.UInt32, active: mi.Bool) -> int:
    """The film splats of the active contributions for observers k, in all."""
    return _total(splats_per_lane(step, k, active))


def outside_shutter(step: TimeStep, k: mi.UInt32, active: mi.Bool) -> int:
    """The splats of the active contributions for k into closed films, in all."""
    return _total(closed_per_lane(step, k, active))
