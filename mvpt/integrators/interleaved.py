"""Several jobs of one scene and rig rendered in turn, a pass of each at a time.

For comparisons at equal time on a machine whose speed drifts: every job
runs under the same load, and each counts only its own time against its
budget (:meth:`~mvpt.integrators.renderer.Renderer.passes`).
"""

from __future__ import annotations

import time

import mitsuba as mi

from ..job import RenderSettings
from ..kernels import kernel_log
from ..observers import Observer
from ..progress import progress_bar
from .choice import chosen_renderer
from .renderer import Renderer, bound_animation


def render_interleaved(
    scene: mi.Scene,
    observers: list[Observer],
    settings: list[RenderSettings],
    animation=None,
    progress: bool = False,
) -> list[tuple[dict, dict]]:
    """Render several jobs in turn, one pass of each at a time, until every
    one has finished; returns (images, stats) per job.

    ``stats["seconds"]`` is the job's own time, the finishing (image
    formation) and a share choice's pilots (mvpt.integrators.choice) included;
    ``stats["render_seconds"]``, that less the kernel compile time inside it;
    ``stats["compile_seconds"]``, all the job's compile time, its set-up's
    included (:mod:`mvpt.kernels`).  ``progress``: one bar for all the jobs
    (of their summed budgets where all are timed).
    """
    # One binding for all: each pass poses the geometry at its own step times
    # (a second live binding of the same scene would change the second's images).
    with bound_animation(animation, scene) as bound:
        renderers, setup_compile = [], []
        for s in settings:
            with kernel_log() as log:
                make = lambda job, views: _renderer(scene, views, job, bound)  # noqa: E731
                renderer = chosen_renderer(make, s, observers)
            renderers.append(renderer)
            # (The share choice's pilots are in the renderer's own seconds.)
            setup_compile.append(log.compile_seconds - renderer.compile_seconds)
        geometry_seconds = _in_turn(renderers, bound, progress)
        results = []
        for r, geometry, setup in zip(renderers, geometry_seconds, setup_compile, strict=True):
            t0 = time.perf_counter()
            images, stats = r.finish()
            stats["seconds"] = r.seconds + time.perf_counter() - t0
            stats["render_seconds"] = max(stats["seconds"] - r.compile_seconds, 0.0)
            stats["compile_seconds"] = r.compile_seconds + setup
            if bound is not None:
                stats["seconds_setting_geometry"] = geometry
            results.append((images, stats))
    return results


def _renderer(scene, observers, settings: RenderSettings, bound) -> Renderer:
    r = Renderer(scene, observers, settings, None, False, False)
    r.set_motion(bound)
    return r


def _in_turn(renderers: list[Renderer], bound, progress: bool) -> list[float]:
    """A pass of each renderer in turn until all are done; returns each one's
    seconds spent posing the geometry."""
    running = [r.passes() for r in renderers]
    geometry_seconds = [0.0] * len(renderers)
    timed = all(r.timed for r in renderers)
    with progress_bar(progress) as bar:
        task = None
        if bar is not None:
            total = sum(r.settings.time for r in renderers) if timed else None
            task = bar.add_task(f"{len(renderers)} renders in turn", total=total)
        while any(p is not None for p in running):
            for i, p in enumerate(running):
                if p is None:
                    continue
                before = bound.seconds_spent() if bound is not None else 0.0
                if next(p, None) is None:
                    running[i] = None
                if bound is not None:
                    geometry_seconds[i] += bound.seconds_spent() - before
                if bar is not None:
                    bar.update(task, completed=sum(r.seconds for r in renderers))
        if bar is not None and timed:  # the last passes are cut to what is left
            bar.update(task, completed=total)
    return geometry_seconds
