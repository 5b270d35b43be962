"""Integrators: the shared path-extension loop and the two rendering methods.

:func:`render_job` runs passes of native samples over all observers, chunked
to bound memory, with either method, until the spp count or the time budget
is reached.
"""

from __future__ import annotations

import time

import drjit as dr
import mitsuba as mi

from ..camera import CameraArray
from ..errors import MvptError
from ..film import Film
from ..job import RenderSettings
from ..observers import Observer
from . import independent, multiview
from .pathcore import PathSettings
from .wavefront import chunk_seed, chunks, make_sampler, native_samples

#: Samples per pixel of one pass in time-budget mode.
TIME_MODE_PASS_SPP = 4


def render_job(
    scene: mi.Scene,
    observers: list[Observer],
    settings: RenderSettings,
    progress: bool = False,
    path: PathSettings | None = None,
) -> tuple[dict, dict]:
    """Render all observers; returns (images by name, stats).

    ``path`` overrides the path-tracing settings derived from ``settings``
    (tests use it to build deliberately broken estimators).
    """
    if any(o.pixel_filter != "box" for o in observers):
        raise MvptError("only the box pixel filter is available yet", key="pixel_filter")
    cameras = CameraArray(observers)
    film = Film(cameras)
    if path is None:
        path = PathSettings(max_depth=settings.max_depth, rr_depth=settings.rr_depth)
    stats: dict = {"passes": 0}
    timed = settings.time is not None
    spp_pass = TIME_MODE_PASS_SPP if timed else settings.spp
    sampler = make_sampler(settings.sampler, spp_pass)
    # Some samplers round the count (multijitter: 32 -> 35); use what they give.
    spp_pass = sampler.sample_count()
    total_lanes = cameras.pixel_total * spp_pass
    max_lanes = settings.wavefront_size
    if settings.method == "multiview":
        # P prefixes expand to P * K pair lanes: bound those.
        options = multiview.MultiviewSettings.from_dict(settings.multiview)
        materials = multiview.MaterialTable(scene)
        max_lanes = max(spp_pass, settings.wavefront_size // len(observers))
    pass_chunks = list(chunks(total_lanes, spp_pass, max_lanes))

    from ..api import _progress

    t0 = time.perf_counter()
    budget = settings.time or 0.0
    unit = "s" if timed else "spp"
    with _progress(progress, 0, "render") as bar:
        task = None
        if bar is not None:
            total = budget if timed else len(pass_chunks)
            task = bar.add_task(f"{settings.method} [{len(observers)} views]", total=total)
        pass_index = 0
        last_pass = 0.0
        while True:
            t_pass = time.perf_counter()
            for ci, (start, count) in enumerate(pass_chunks):
                seed = chunk_seed(settings.seed, pass_index, ci)
                samples = native_samples(cameras, sampler, spp_pass, start, count, seed)
                if settings.method == "multiview":
                    multiview.render_chunk(
                        scene,
                        cameras,
                        film,
                        sampler,
                        samples,
                        path,
                        options,
                        materials,
                        seed ^ 0x5BD1E995,
                        stats,
                    )
                else:
                    independent.render_chunk(scene, cameras, film, sampler, samples, path, stats)
                # Kernel launches are asynchronous: wait, so that time budgets
                # and the progress bar measure finished work.
                dr.sync_thread()
                if bar is not None and not timed:
                    bar.update(task, advance=1)
            film.add_samples(spp_pass)
            pass_index += 1
            last_pass = time.perf_counter() - t_pass
            elapsed = time.perf_counter() - t0
            if bar is not None and timed:
                bar.update(
                    task, completed=min(elapsed, budget), description=f"{film.spp:.0f} {unit}"
                )
            if not timed or elapsed + last_pass > budget:
                break
    stats["passes"] = pass_index
    if "contributions" in stats:
        stats["contributions_per_path"] = stats["contributions"] / max(stats["paths"], 1)
    stats["spp"] = {o.name: film.spp for o in observers}
    stats["nonfinite_samples"] = film.nonfinite_count()
    return film.images(), stats
