"""The Python API: build a job, render it, get NumPy images and a stats dict.

::

    import mvpt
    job = mvpt.Job(scene="cornell-box", rig="stereo:0.065", resolution=(128, 128))
    job.settings.spp = 64
    result = mvpt.render(job)
    left = result.images["cam-left"]          # (128, 128, 3) float32, linear
    result.save("out/stereo")                 # views/*.exr, views/*.png, contact sheet, stats

The CLI (:mod:`mvpt.cli`) is a thin layer over :func:`render`.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from . import backend
from .errors import MvptError
from .job import Job
from .observers import Observer, parse_rig, validate_observers


@dataclass
class RenderResult:
    observers: list[Observer]
    images: dict[str, np.ndarray]
    stats: dict

    def save(self, out_dir: str | Path) -> list[Path]:
        """Write OUT/views/NAME.{exr,png}, OUT/contact-sheet.png and OUT/stats.json."""
        from .io import contact_sheet, write_exr, write_png, write_stats

        out = Path(out_dir)
        written = []
        for obs in self.observers:
            img = self.images[obs.name]
            for ext, writer in ((".exr", write_exr), (".png", write_png)):
                path = out / "views" / f"{obs.name}{ext}"
                writer(path, img)
                written.append(path)
        sheet = out / "contact-sheet.png"
        contact_sheet([(o.name, self.images[o.name]) for o in self.observers], sheet)
        stats_path = out / "stats.json"
        write_stats(stats_path, self.stats)
        return written + [sheet, stats_path]


def resolve_observers(job: Job, cameras: list[Observer]) -> list[Observer]:
    """Explicit observers, else the rig around the scene camera, else the scene cameras."""
    if job.observers:
        observers = list(job.observers)
    else:
        if not cameras:
            raise MvptError(
                "the scene has no camera: add a <sensor> to the XML file or give observers",
                key="observers",
            )
        observers = parse_rig(job.rig, cameras[0]) if job.rig else list(cameras)
    if job.resolution is not None:
        w, h = job.resolution
        observers = [replace(o, width=w, height=h) for o in observers]
    return validate_observers(observers)


def _progress(enabled: bool, total: float, description: str):
    if not enabled:
        return contextlib.nullcontext(None)
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.percentage:>5.1f}%"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=False,
    )


def render(job: Job, progress: bool | None = None) -> RenderResult:
    """Render ``job`` with its method; returns images (linear RGB) and stats."""
    settings = job.settings.validate()
    variant = backend.set_backend(settings.backend)
    from .integrators import render_job
    from .scene.loader import load_scene

    loaded = load_scene(job.scene, job.params)
    observers = resolve_observers(job, loaded.cameras)
    show = (not settings.quiet) if progress is None else progress
    t_start = time.perf_counter()
    images, stats = render_job(loaded.scene, observers, settings, progress=show)
    seconds = time.perf_counter() - t_start
    native = sum(o.pixel_count * stats["spp"][o.name] for o in observers)
    stats = {
        "method": settings.method,
        "scene": loaded.source,
        "variant": variant,
        "sampler": settings.sampler,
        "seed": settings.seed,
        "max_depth": settings.max_depth,
        "observers": len(observers),
        "resolution": {o.name: [o.width, o.height] for o in observers},
        **stats,
        "native_samples": native,
        "seconds": seconds,
        "msamples_per_s": native / seconds / 1e6 if seconds > 0 else 0.0,
    }
    return RenderResult(observers=observers, images=images, stats=stats)


def render_demo(out_dir: str | Path = "demo-out", progress: bool = True) -> RenderResult:
    """The built-in demo: ``cornell-box`` seen by a 3x3 camera grid at 256x256."""
    job = Job(scene="cornell-box", rig="grid:3x3:0.05", resolution=(256, 256))
    job.settings.spp = 64
    result = render(job, progress=progress)
    result.save(out_dir)
    return result
