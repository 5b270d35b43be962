"""The methods compared, each rendered for a time budget (or an spp count).

* :class:`MitsubaPath`: Mitsuba's ``path`` integrator, one ``mi.render`` per
  observer with a sensor from :func:`mvpt.camera.sensor_dict`.  In time mode it
  renders passes of a few spp (different seeds) and averages them until the
  time is spent; the pass size doubles (up to :data:`MAX_PASS_SPP`) while a pass
  takes under 1/32 of the budget, so that per-call overhead does not dominate.
  ``np.array(img)`` inside the timed region forces Dr.Jit's asynchronous
  kernels to finish.  It stops like ``render_job`` does: before a pass that
  would overrun the budget.  Mitsuba 3 moves no geometry within a render, so
  an animated job (or one whose shutters differ) is rendered as mvpt's motion
  passes are (:mod:`mvpt.integrators.timing`): each pass at N_t stratified
  times t_i (golden-ratio offsets across passes), the scene posed at t_i,
  every observer open at t_i rendered there and weighted by its shutter
  weight w_k(t_i) = Delta / (N_t (t1 - t0)), so that the pass estimates
  observer k's box-shutter integral.
* :func:`settings_for`: the settings of our methods by name ('independent',
  'multiview', 'multiview-adaptive'), rendered by :mod:`mvpt.compare.equal_time`.
"""

from __future__ import annotations

import time
from dataclasses import fields, replace

import numpy as np

from ..job import RenderSettings
from ..observers import Observer
from .equal_time import Run

#: The samplers tried for Mitsuba's ``path``; the better one is kept.
MITSUBA_SAMPLERS = ("multijitter", "ldsampler")
PASS_SPP = 4
MAX_PASS_SPP = 64


def has_adaptive() -> bool:
    """Whether :class:`RenderSettings` has an ``adaptive`` switch yet."""
    return "adaptive" in {f.name for f in fields(RenderSettings)}


class MitsubaPath:
    """Mitsuba's ``path`` integrator with one sampler, for every observer."""

    def __init__(
        self,
        scene,
        observers: list[Observer],
        sampler: str,
        max_depth: int,
        rr_depth: int,
        max_pass_spp: int = MAX_PASS_SPP,
        animation=None,
    ):
        import mitsuba as mi

        from ..integrators.timing import needs_time, steps_per_pass

        self.scene = scene
        self.observers = observers
        #: What moves (None: nothing), posed at each time step of a motion pass.
        self.animation = animation if animation is not None and not animation.is_static else None
        #: Time steps per pass where time plays a part (motion), else None.
        self.steps = None
        if needs_time(observers, self.animation is not None):
            self.steps = steps_per_pass(observers, 1)
        self.sampler = sampler
        self.integrator = mi.load_dict(
            {"type": "path", "max_depth": max_depth, "rr_depth": rr_depth}
        )
        self._sensors: dict = {}
        self.max_pass_spp = max_pass_spp

    def _sensor(self, i: int, spp: int):
        """(sensor, the spp its sampler really takes) for observer i; cached."""
        import mitsuba as mi

        from ..backend import mitsuba_warnings_off
        from ..camera import sensor_dict

        if (i, spp) not in self._sensors:
            with mitsuba_warnings_off():  # the rounded spp is read back below
                sensor = mi.load_dict(sensor_dict(self.observers[i], spp, self.sampler))
            self._sensors[(i, spp)] = (sensor, int(sensor.sampler().sample_count()))
        return self._sensors[(i, spp)]

    def _time_steps(self, seed: int, pass_index: int) -> list[tuple[float | None, np.ndarray]]:
        """(t, (K,) shutter weights w_k(t), 0 where closed) of a pass's time steps;
        one step (None, 1) where time plays no part."""
        if self.steps is None:
            return [(None, np.ones(len(self.observers)))]
        from ..integrators.timing import pass_times, time_steps

        shifts = np.random.default_rng([seed, 7]).random(self.steps)
        rng = np.random.default_rng([seed, pass_index])
        steps = time_steps(
            self.observers, self.steps, rng, unit_times=pass_times(pass_index, shifts)
        )
        return [
            (s.t, np.where(s.open_host, np.array(s.weight, dtype=np.float64), 0.0)) for s in steps
        ]

    def render(self, seconds: float | None = None, spp: int = PASS_SPP, seed: int = 0) -> Run:
        """Render every observer for ``seconds`` (passes), or once with ``spp``."""
        from ..integrators.renderer import bound_animation

        with bound_animation(self.animation, self.scene) as bound:
            return self._render(bound, seconds, spp, seed)

    def _render(self, bound, seconds: float | None, spp: int, seed: int) -> Run:
        import mitsuba as mi

        n = len(self.observers)
        sums = [np.zeros((o.height, o.width, 3)) for o in self.observers]
        counts = [0] * n  # the passes' spp: what the sums are divided by
        traced = [0] * n  # samples per pixel traced (motion: at the steps it is open)
        pass_spp = PASS_SPP if seconds is not None else spp
        t0 = time.perf_counter()
        pass_index = 0
        while True:
            t_pass = time.perf_counter()
            steps = self._time_steps(seed, pass_index)
            for j, (t, weights) in enumerate(steps):
                if bound is not None:
                    bound.set_time(t)
                for i in map(int, np.flatnonzero(weights > 0)):
                    sensor, taken = self._sensor(i, pass_spp)
                    s = (seed * 0x9E3779B1 + (pass_index * len(steps) + j) * n + i) & 0x7FFFFFFF
                    img = mi.render(
                        self.scene, sensor=sensor, integrator=self.integrator, spp=taken, seed=s
                    )
                    sums[i] += np.array(img)[..., :3] * (taken * weights[i])
                    traced[i] += taken
            for i in range(n):
                counts[i] += self._sensor(i, pass_spp)[1]
            pass_index += 1
            last = time.perf_counter() - t_pass
            elapsed = time.perf_counter() - t0
            if seconds is None:
                break
            if last < seconds / 32 and pass_spp < self.max_pass_spp:
                pass_spp, last = 2 * pass_spp, 2 * last
            if elapsed + last > seconds:
                break
        seconds_used = time.perf_counter() - t0
        names = [o.name for o in self.observers]
        images = {
            k: (s / c).astype(np.float32) for k, s, c in zip(names, sums, counts, strict=True)
        }
        spp_used = dict(zip(names, map(float, traced), strict=True))
        stats = {"passes": pass_index, "sampler": self.sampler}
        return Run("path", images, seconds_used, spp_used, stats)


def settings_for(
    base: RenderSettings, name: str, seconds: float | None = None, spp: int | None = None,
    seed: int = 0,
) -> RenderSettings:  # fmt: skip
    """Our method ``name`` ('independent', 'multiview', 'multiview-adaptive') on the
    job's ``base`` settings, for ``seconds`` or ``spp``, quiet."""
    changes = {"method": name.removesuffix("-adaptive"), "time": seconds, "seed": seed}
    if spp is not None:
        changes["spp"] = spp
    if name.endswith("-adaptive"):
        changes["adaptive"] = True
    return replace(base, quiet=True, **changes).validate()
