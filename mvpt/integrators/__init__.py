"""Integrators: the shared path-extension loop and the two rendering methods.

:func:`render_job` runs passes of native samples over all observers, chunked
to bound memory, with either method, until the spp count or the time budget
is reached.
"""

from __future__ import annotations

import time

import drjit as dr
import mitsuba as mi
import numpy as np

from ..adaptive import PILOT_PASSES, SampleMap, relative_error
from ..camera import CameraArray
from ..errors import MvptError
from ..film import Film
from ..job import RenderSettings
from ..observers import Observer
from . import independent, multiview
from .pathcore import PathSettings
from .wavefront import chunk_seed, chunks, make_sampler, mapped_samples, native_samples

#: Samples per pixel of one pass in time-budget mode.
TIME_MODE_PASS_SPP = 4


def render_job(
    scene: mi.Scene,
    observers: list[Observer],
    settings: RenderSettings,
    progress: bool = False,
    path: PathSettings | None = None,
    broken_density: bool = False,
) -> tuple[dict, dict]:
    """Render all observers; returns (images by name, stats).

    Passes: one pass of ``settings.spp`` (fixed spp), or passes of
    TIME_MODE_PASS_SPP until ``settings.time`` is spent; with
    ``settings.adaptive`` passes of TIME_MODE_PASS_SPP samples per pixel on
    average, the first two uniform and the others from the sample map
    (mvpt.adaptive), until the spp budget, the time or the target error.

    ``path`` and ``broken_density`` build deliberately broken estimators for
    tests (``broken_density``: uniform densities in the weights whatever the map).
    """
    if any(o.pixel_filter != "box" for o in observers):
        raise MvptError("only the box pixel filter is available yet", key="pixel_filter")
    cameras = CameraArray(observers)
    # Even and odd passes go to two half films: their difference is the error estimate.
    halves = (Film(cameras), Film(cameras))
    if path is None:
        path = PathSettings(max_depth=settings.max_depth, rr_depth=settings.rr_depth)
    stats: dict = {"passes": 0}
    timed = settings.time is not None
    adaptive = settings.adaptive
    spp_pass = TIME_MODE_PASS_SPP if (timed or adaptive) else settings.spp
    sampler = make_sampler(settings.sampler, spp_pass)
    # Some samplers round the count (multijitter: 32 -> 35); use what they give.
    spp_pass = sampler.sample_count()
    # Adaptive passes have a varying count per pixel: only the independent sampler fits.
    map_sampler = make_sampler("independent", 1) if adaptive else None
    passes_wanted = max(1, -(-settings.spp // spp_pass)) if adaptive and not timed else 1
    max_lanes = settings.wavefront_size
    if settings.method == "multiview":
        # P prefixes expand to P * K pair lanes: bound those.
        options = multiview.MultiviewSettings.from_dict(settings.multiview)
        materials = multiview.MaterialTable(scene)
        max_lanes = max(spp_pass, settings.wavefront_size // len(observers))
    sample_map = SampleMap(cameras)
    errors: list[float] = []

    from ..api import _progress

    t0 = time.perf_counter()
    budget = settings.time or 0.0
    with _progress(progress, 0, "render") as bar:
        task = None
        if bar is not None:
            total = budget if timed else passes_wanted
            task = bar.add_task(f"{settings.method} [{len(observers)} views]", total=total)
        pass_index = 0
        while True:
            t_pass = time.perf_counter()
            film = halves[pass_index % 2]
            mapped = adaptive and pass_index >= PILOT_PASSES
            if mapped:
                rel = relative_error(halves[0].images(), halves[1].images(), cameras)
                sample_map.set_from_error(rel, spp_pass)
            else:
                sample_map.set_uniform(spp_pass)
            sample_map.record()
            if mapped:
                counts = sample_map.counts
                cumulative = mi.UInt32(np.concatenate([[0], np.cumsum(counts)[:-1]]))
                density_host = counts.astype(np.float32) / np.float32(spp_pass)
                density = mi.Float(np.ones_like(density_host) if broken_density else density_host)
                pass_chunks = list(chunks(sample_map.lanes, 1, max_lanes))
            else:
                density = None
                pass_chunks = list(chunks(cameras.pixel_total * spp_pass, spp_pass, max_lanes))
            for ci, (start, count) in enumerate(pass_chunks):
                seed = chunk_seed(settings.seed, pass_index, ci)
                if mapped:
                    samples = mapped_samples(
                        cameras, map_sampler, cumulative, density, start, count, seed
                    )
                    chunk_sampler = map_sampler
                else:
                    samples = native_samples(cameras, sampler, spp_pass, start, count, seed)
                    chunk_sampler = sampler
                if settings.method == "multiview":
                    multiview.render_chunk(
                        scene,
                        cameras,
                        film,
                        chunk_sampler,
                        samples,
                        path,
                        options,
                        materials,
                        seed ^ 0x5BD1E995,
                        stats,
                        density_map=density,
                    )
                else:
                    independent.render_chunk(
                        scene, cameras, film, chunk_sampler, samples, path, stats
                    )
                # Kernel launches are asynchronous: wait, so that time budgets
                # and the progress bar measure finished work.
                dr.sync_thread()
            film.add_samples(spp_pass)
            pass_index += 1
            last_pass = time.perf_counter() - t_pass
            elapsed = time.perf_counter() - t0
            error = None
            if adaptive and pass_index >= PILOT_PASSES:
                rel = relative_error(halves[0].images(), halves[1].images(), cameras)
                error = float(np.mean(rel))
                errors.append(error)
            if bar is not None:
                spp_now = halves[0].spp + halves[1].spp
                text = f"{spp_now:.0f} spp" + (f", rel. error {error:.4f}" if error else "")
                done = min(elapsed, budget) if timed else pass_index
                bar.update(task, completed=done, description=text)
            if timed:
                if elapsed + last_pass > budget:
                    break
            elif pass_index >= passes_wanted:
                break
            if settings.target_error is not None and error is not None:
                if error <= settings.target_error:
                    break
    film = halves[0].merged_with(halves[1])
    stats["passes"] = pass_index
    if "contributions" in stats:
        stats["contributions_per_path"] = stats["contributions"] / max(stats["paths"], 1)
    per_view_spp = sample_map.per_observer(sample_map.total)
    stats["spp"] = {o.name: float(per_view_spp[o.name].mean()) for o in observers}
    stats["nonfinite_samples"] = film.nonfinite_count()
    images = film.images()
    if adaptive:
        stats["adaptive_sampling"] = {"errors_per_pass": errors, "pilot_passes": PILOT_PASSES}
        rel = relative_error(halves[0].images(), halves[1].images(), cameras)
        stats["_maps"] = {
            "samples": per_view_spp,
            "error": sample_map.per_observer(rel.astype(np.float32)),
        }
    return images, stats
