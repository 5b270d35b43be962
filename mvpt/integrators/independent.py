"""The independent method: one ordinary path per native sample, every observer at once.

This is the baseline every speed-up is measured against, and what the
multi-view method reduces to with sharing off.
"""

from __future__ import annotations

import mitsuba as mi

from .context import Chunk, RenderContext
from .pathcore import trace_path
from .timing import splat


def render_chunk(ctx: RenderContext, chunk: Chunk) -> None:
    """Trace one path per native sample and splat L / D into its own pixel.

    D = n(p) / n_ref is the native density of the pixel (1 for uniform passes);
    a motion pass also multiplies by the time weight w_l(t) and, for a leader
    of coincident observers (multi-view method), splats into each open member
    (mvpt.integrators.timing).
    """
    ctx.launch(trace_chunk, ctx, chunk)
    stats, count = ctx.stats, chunk.samples.count
    stats["paths"] = stats.get("paths", 0) + count
    stats["camera_rays"] = stats.get("camera_rays", 0) + count


def trace_chunk(ctx: RenderContext, chunk: Chunk) -> None:
    """The chunk's kernel (no host reads: mvpt.integrators.frozen)."""
    scene, cameras, path = ctx.scene, ctx.cameras, ctx.path
    film, sampler, samples, step = chunk.film, chunk.sampler, chunk.samples, chunk.step
    t = 0.0 if step is None else step.t
    ray = cameras.sample_ray(samples.observer, samples.film, samples.lens, time=t)
    first = ctx.first_emission(film, samples.observer, samples.film)
    L = trace_path(
        scene, sampler, ray, path, mi.Bool(True), first_vertex=samples.vertex(),
        first_emission=first,
    )  # fmt: skip
    density = samples.density * film.coverage(samples.observer, samples.film)
    splat(film, step, samples.observer, samples.film, L, 1.0 / density, True, chunk.extra_map)
    chunk.evaluate()
