"""Time: which observers are open when, and the shutter weights (paper section 4.1.2).

A path is traced at one precise time t and shared only among the observers
whose shutter contains t.  Observer k's pixel integral carries the box shutter
weight s_k(t) = 1 / (t1 - t0) on [t0, t1).

A motion pass covers the time range [t_min, t_max] of all shutters with N_t
jittered strata, one time step t_i per stratum (density N_t / Delta on it).
Each step gives every pixel of every open observer ``spp_step`` native
samples, so the pass estimate of observer k's pixel is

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
from dataclasses import dataclass

import mitsuba as mi
import numpy as np

from ..observers import Observer


@dataclass
class TimeStep:
    t: float
    open_host: np.ndarray  # (K,) bool
    open: mi.Bool  # (K,) shutter contains t
    shares_host: np.ndarray  # (K,) bool: who may take part in sharing at t (the open ones)
    weight: mi.Float  # (K,) w_k(t) = s_k(t) * Delta / N_t, 0 where closed


def needs_time(observers: list[Observer], animated: bool) -> bool:
    """Static scene and identical shutters: time plays no part (every path at any t)."""
    return animated or len({(o.t0, o.t1) for o in observers}) > 1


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
) -> list[TimeStep]:
    """Jittered times t_i = t_min + (i + xi_i) Delta / N_t with who is open and the weights.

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
    for i in range(n_steps):
        t = t_min + (i + rng.random()) * span / n_steps if span > 0 else t_min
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
        out.append(
            TimeStep(
                t=float(t),
                open_host=is_open,
                open=mi.Bool(is_open),
                shares_host=shares,
                weight=mi.Float((weight * pass_spp).astype(np.float32)),
            )
        )
    return out
