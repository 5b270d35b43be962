"""The Python API: build a job, render it, get NumPy images and a stats dict.

::

    import mvpt
    job = mvpt.Job(scene="cornell-box", rig="stereo:0.065", resolution=(128, 128))
    job.settings.spp = 64
    result = mvpt.render(job)
    left = result.images["cam-left"]          # (128, 128, 3) float32, linear
    result.save("out/stereo")                 # views/*.exr, views/*.png, contact sheet, stats

:func:`render_halves` renders a job as two halves, whose difference estimates its
error; :func:`render_demo` is ``mvpt demo``.  Both run on the equal-time driver
(:mod:`mvpt.compare.equal_time`).  The CLI (:mod:`mvpt.cli`) is a thin layer over
this module.
"""

from __future__ import annotations

import re
import sys
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from . import backend
from .errors import MvptError
from .job import Job
from .observers import Observer, validate_observers

if TYPE_CHECKING:  # pragma: no cover
    from .scene.target import Target


@dataclass
class RenderResult:
    observers: list[Observer]
    images: dict[str, np.ndarray]
    stats: dict
    #: Adaptive renders: {"samples": {name: (H, W)}, "error": {name: (H, W)}}.
    maps: dict | None = None
    #: What :meth:`save` writes besides the views (the job's ``export``, ``export_split``).
    export: tuple[str, ...] = ()
    export_split: float | None = None
    #: ``denoise`` jobs: every view denoised (mvpt.denoise), by name.
    denoised: dict[str, np.ndarray] | None = None
    #: Renders with AOVs (settings.aov, rgba): {name: {channel: array}}, channels
    #: "alpha" (H, W), "depth" and "distance" (H, W), "normal" and "albedo" (H, W, 3),
    #: with rgba "background" (H, W, 3) (mvpt.integrators.aovs).
    aovs: dict[str, dict[str, np.ndarray]] | None = None
    #: Views written as RGBA (settings.rgba): :meth:`rgba_image`.
    rgba: bool = False
    #: Stopped by Ctrl-C after a pass (checkpointed renders): the images so far.
    interrupted: bool = False

    def rgba_image(self, name: str) -> np.ndarray:
        """View ``name`` as (H, W, 4) premultiplied RGBA, background transparent
        (mvpt.io.aovs.rgba_image); needs a render with rgba."""
        from .io import rgba_image

        if not self.aovs or "background" not in self.aovs[name]:
            raise MvptError("the render has no alpha: render it with rgba", key="rgba")
        return rgba_image(self.images[name], self.aovs[name])

    def save_movie(self, path: Path, images: dict | None = None) -> Path | None:
        """An MP4 of the frames (``images``, default the noisy ones), in order, for
        frame sequences; None otherwise."""
        fps = _frame_rate(self.observers)
        if fps is None:
            return None
        from .io import write_mp4

        images = self.images if images is None else images
        return write_mp4(path, [images[o.name] for o in self.observers], fps)

    def save(self, out_dir: str | Path) -> list[Path]:
        """Write OUT/views/NAME.{exr,png}, OUT/contact-sheet.png, OUT/stats.json, and for
        frame sequences OUT/movie.mp4, for adaptive renders OUT/adaptive/.  The AOVs
        are extra channels of each view's EXR (mvpt.io.aovs); with rgba both files
        are RGBA.  Denoised renders also write views/NAME.denoised.{exr,png} (RGB),
        contact-sheet.denoised.png and movie.denoised.mp4; then the exports
        (:meth:`save_exports`)."""
        from .io import (
            contact_sheet,
            exr_channels,
            write_adaptive_maps,
            write_exr,
            write_png,
            write_stats,
        )

        out = Path(out_dir)
        written = []
        for obs in self.observers:
            img = self.rgba_image(obs.name) if self.rgba else self.images[obs.name]
            aovs = (self.aovs or {}).get(obs.name)
            path = out / "views" / f"{obs.name}.exr"
            written.append(write_exr(path, img, exr_channels(aovs, self.rgba)))
            written.append(write_png(out / "views" / f"{obs.name}.png", img))
            if self.denoised:
                for ext, writer in ((".exr", write_exr), (".png", write_png)):
                    path = out / "views" / f"{obs.name}.denoised{ext}"
                    written.append(writer(path, self.denoised[obs.name]))
        kinds = [("", self.images)] + ([(".denoised", self.denoised)] if self.denoised else [])
        for suffix, images in kinds:
            sheet = out / f"contact-sheet{suffix}.png"
            contact_sheet([(o.name, images[o.name]) for o in self.observers], sheet)
            written.append(sheet)
            movie = self.save_movie(out / f"movie{suffix}.mp4", images)
            if movie is not None:
                written.append(movie)
        stats_path = out / "stats.json"
        write_stats(stats_path, self.stats)
        written.append(stats_path)
        if self.maps:
            written += write_adaptive_maps(out / "adaptive", self.maps)
        return written + self.save_exports(out)

    def save_exports(self, out_dir: str | Path) -> list[Path]:
        """The exports of :attr:`export` for the views under OUT/views: nerf
        (OUT/views/transforms.json, split files with export_split), colmap
        (OUT/sparse/0/{cameras,images,points3D}.txt, images in OUT/views) and quilt
        (OUT/SCENE_qs{cols}x{rows}a{aspect}.png, views in order, view 0 bottom left)."""
        from .io import write_colmap, write_nerf, write_quilt

        out, written = Path(out_dir), []
        images = [f"{o.name}.png" for o in self.observers]  # as save writes them
        if "nerf" in self.export:
            written += write_nerf(out / "views", self.observers, images, self.export_split)
        if "colmap" in self.export:
            written += write_colmap(out / "sparse" / "0", self.observers, images)
        if "quilt" in self.export:
            scene = str(self.stats.get("scene", "quilt")).removeprefix("builtin:")
            views = [self.images[o.name] for o in self.observers]
            written.append(write_quilt(out, Path(scene).stem, views))
        return written


def _frame_rate(observers: list[Observer]) -> float | None:
    """Frames per second if the observers are the frames of one sequence (frames rig)."""
    if len(observers) < 2 or not all(re.search(r"-frame\d{4}$", o.name) for o in observers):
        return None
    step = observers[1].t0 - observers[0].t0
    return 1.0 / step if step > 0 else None


def resolve_observers(
    job: Job,
    cameras: list[Observer],
    animation=None,
    target: Target | None = None,
    time_range: tuple[float, float] | None = None,
) -> list[Observer]:
    """Explicit observers, else the camera file's, else the rig around the scene
    camera, else the scene cameras.

    ``target`` (:func:`rig_target`) is the point a rig turns about; None: the
    scene camera's own target.  ``time_range``: an imported animation's, which a
    frames rig spans (mvpt.observers.rig_frames).  The resolution is set before
    the rig is built, so that off-axis rigs shift their films at the final size.
    """
    if job.resolution is not None:
        w, h = job.resolution
        cameras = [o.resized(w, h) for o in cameras]
    if job.observers:
        observers = list(job.observers)
    elif job.cameras is not None:
        observers = job.camera_observers()
    else:
        if not cameras:
            raise MvptError(
                "the scene has no camera: add a <sensor> to the XML file or give observers",
                key="observers",
            )
        path = None
        if animation is not None and animation.camera is not None:
            base = cameras[0]

            def path(t):
                return animation.camera.at(base, t)

        rig = job.parsed_rig()
        point = None if target is None else target.point
        observers = rig.build(cameras[0], path, point, time_range) if rig else list(cameras)
    if job.resolution is not None:
        w, h = job.resolution
        observers = [o.resized(w, h) for o in observers]
    if job.pixel_filter is not None:
        observers = [replace(o, pixel_filter=job.pixel_filter) for o in observers]
    return validate_observers(observers)


def rig_target(job: Job, loaded) -> Target | None:
    """The point the job's rig turns about (None for rigs without one):
    ``job.target``, else what the scene's first camera looks at (mvpt.scene.target)."""
    rig = job.parsed_rig()
    if job.observers or rig is None or not rig.uses_target or not loaded.cameras:
        return None
    from .scene.target import look_at_point

    base = loaded.cameras[0]
    if job.resolution is not None:
        base = base.resized(*job.resolution)
    return look_at_point(loaded.scene, base, job.target, loaded.aimed)


def _load(job: Job):
    """(settings, Mitsuba variant, loaded scene, animation, observers) of a job;
    the settings' method is "independent" or "multiview" ("auto" resolved).
    ``loaded.rig_target`` is the rig's target (:func:`rig_target`), for stats.json."""
    settings = job.validate().settings
    variant = backend.set_backend(settings.backend)
    if settings.threads is not None:
        import drjit

        drjit.set_thread_count(settings.threads)
    from .scene.loader import ImportOptions, load_scene

    loaded = load_scene(job.scene, job.params, ImportOptions(job.animation_name, job.envmap))
    for line in loaded.fallbacks:  # what the file asks that mvpt maps otherwise, once each
        print(f"mvpt: warning: {line}", file=sys.stderr)
    # The job file's animation replaces the scene's own.
    animation = job.animation or loaded.animation
    loaded.rig_target = rig_target(job, loaded)
    time_range = loaded.time_range if animation is loaded.animation else None
    observers = resolve_observers(job, loaded.cameras, animation, loaded.rig_target, time_range)
    return settings.for_observers(observers), variant, loaded, animation, observers


def _result(settings, variant, loaded, observers, images, stats, seconds) -> RenderResult:
    """The RenderResult of one finished render: images and the stats of stats.json."""
    maps = stats.pop("_maps", None)
    aovs = stats.pop("_aovs", None)
    stats.pop("_weight_sums", None)  # per-pixel arrays, for tests
    native = sum(o.pixel_count * stats["spp"][o.name] for o in observers)
    # Kernel compile time (mvpt.kernels): all of this job's, warm-up included;
    # render_seconds: ``seconds`` less the compile time inside it.
    compile_seconds = stats.pop("compile_seconds", 0.0)
    render_seconds = stats.pop("render_seconds", max(seconds - compile_seconds, 0.0))
    stats = {
        "method": settings.method,
        "method_asked": settings.method_asked or settings.method,
        "scene": loaded.source,
        "variant": variant,
        "sampler": settings.sampler,
        "seed": settings.seed,
        "max_depth": settings.max_depth,
        "adaptive": settings.adaptive,
        **(_multiview_options(settings) if settings.method == "multiview" else {}),
        "observers": len(observers),
        **({"target": loaded.rig_target.as_dict()} if loaded.rig_target else {}),
        "resolution": {o.name: [o.width, o.height] for o in observers},
        **stats,
        "native_samples": native,
        "seconds": seconds,
        "compile_seconds": compile_seconds,
        "render_seconds": render_seconds,
        "msamples_per_s": native / seconds / 1e6 if seconds > 0 else 0.0,
    }
    return RenderResult(
        observers=observers, images=images, stats=stats, maps=maps, aovs=aovs, rgba=settings.rgba
    )


def _multiview_options(settings) -> dict:
    """The multi-view method's switches, defaults filled in (stats.json)."""
    return {"multiview": asdict(settings.multiview)}


def render(
    job: Job,
    progress: bool | None = None,
    checkpoints: bool | None = None,
    recipe: dict | None = None,
) -> RenderResult:
    """Render ``job`` with its method; returns images (linear RGB) and stats.

    ``checkpoints`` (default: where the job has ``checkpoint_every`` or
    ``resume``): write OUT/checkpoint/ and the previews after passes, resume
    from ``job.resume``, stop after the pass on Ctrl-C (mvpt.checkpoint);
    ``recipe``: how the CLI gave the job, kept in the manifest."""
    from .denoise import unavailable
    from .integrators import DENOISER_CHANNELS, render_job

    settings, variant, loaded, animation, observers = _load(job)
    show = (not settings.quiet) if progress is None else progress
    why = unavailable() if job.denoise else None
    features = DENOISER_CHANNELS if job.denoise and why is None else ()
    if checkpoints is None:
        checkpoints = job.checkpoint_every is not None or job.resume is not None
    driver = None
    if job.resume is not None:  # its passes as the checkpoint's; checked before Ray starts
        settings = _resumed_passes(job, settings)
        if checkpoints:
            driver = _checkpoints(job, loaded, observers, settings, animation, recipe)
    t_start = time.perf_counter()
    try:
        with _workers(job, settings, observers) as pool:
            if pool is not None:
                settings = pool.settings
            if checkpoints and driver is None:
                driver = _checkpoints(job, loaded, observers, settings, animation, recipe)
            images, stats = render_job(
                loaded.scene, observers, settings, progress=show, animation=animation,
                aovs=features, driver=driver, run_passes=pool.run if pool is not None else None,
            )  # fmt: skip
    finally:
        if driver is not None:
            driver.close()
    seconds = time.perf_counter() - t_start
    if driver is not None:
        stats["checkpoints"] = {
            "written": len(driver.written),
            "seconds": sum(t for t, _ in driver.written),
            "bytes": driver.written[-1][1] if driver.written else 0,
            "resumed_passes": len(driver.resume.records) if driver.resume is not None else 0,
        }
    result = _result(settings, variant, loaded, observers, images, stats, seconds)
    result.export, result.export_split = job.export or (), job.export_split
    result.interrupted = driver is not None and driver.interrupted
    if job.denoise:
        _denoise(result, why, settings)
    return result


def _resumed_passes(job: Job, settings):
    """Resuming: the checkpoint's pass size where none is given (a render on
    workers sized its passes by their number, mvpt.workers.driver)."""
    if settings.pass_spp is not None:
        return settings
    from .checkpoint import FOLDER
    from .integrators.sums import PassSums

    try:
        manifest = PassSums.read_manifest(Path(job.resume) / FOLDER)
    except MvptError as e:
        raise MvptError(f"--resume {job.resume}: {e}") from None
    pass_spp = ((manifest.get("job") or {}).get("settings") or {}).get("pass_spp")
    return replace(settings, pass_spp=pass_spp) if pass_spp is not None else settings


@contextmanager
def _workers(job: Job, settings, observers):
    """The job's Ray workers (mvpt.workers.driver.Pool; its settings: spp
    mode's passes sized for them), None: this process."""
    from .workers.driver import Pool, Workers

    spec = Workers.of_job(job)
    if spec is None:
        yield None
        return
    with Pool(spec, settings, observers) as pool:
        yield pool


def _checkpoints(job: Job, loaded, observers, settings, animation, recipe):
    """The render's checkpoints (mvpt.checkpoint): OUT checked for writing first;
    resuming, the checkpoint checked against the job."""
    from .checkpoint import Checkpoints, job_key, open_resume
    from .io import prepare_out, write_png

    out = prepare_out(job.out_dir)
    key = job_key(job, loaded.source, observers, settings, animation)
    resume = open_resume(job.resume, key)[0] if job.resume is not None else None

    def preview(images: dict) -> None:
        for o in observers:
            write_png(out / "views" / f"{o.name}.png", images[o.name])

    return Checkpoints(out, key, job.checkpoint_every, resume, preview, recipe)


def _denoise(result: RenderResult, why: str | None, settings) -> None:
    """Every view denoised into ``result.denoised`` (stats["denoise"] says how),
    the features then dropped from the AOVs unless asked for; without a working
    denoiser (``why``), one line on stderr and the noisy views only."""

    from .denoise import denoise_views
    from .integrators import DENOISER_CHANNELS

    if why is not None:
        print(f"mvpt: warning: not denoised: {why}", file=sys.stderr)
        result.stats["denoise"] = {"denoised": False, "reason": why}
        return
    t0 = time.perf_counter()
    result.denoised = denoise_views(result.images, result.aovs)
    asked = set(settings.aov_names())
    for channels in result.aovs.values():
        for name in DENOISER_CHANNELS:
            if name not in asked:
                channels.pop(name, None)
    result.stats["denoise"] = {
        "denoised": True,
        "denoiser": "Open Image Denoise (pyoidn), RT filter, HDR, clean albedo and normal;"
        " directly seen emission kept",
        "seconds": time.perf_counter() - t0,
    }


def render_halves(job: Job, seconds: float, progress: bool = False) -> RenderResult:
    """Render ``job`` for ``seconds`` as two independent halves (seeds s and s + 1).

    The image is the mean of the halves; ``stats["rmse_estimate"]`` (per view)
    measures its error without a reference (:func:`mvpt.compare.equal_time.halves_rmse`).
    """
    return render_halves_in_turn([job], seconds, progress)[0]


def render_halves_in_turn(
    jobs: list[Job], seconds: float, progress: bool = False
) -> list[RenderResult]:
    """:func:`render_halves` of jobs that differ only in their settings (the scene,
    rig and observers of the first), at equal time: all halves in turn, a pass of
    each at a time, after an untimed warm-up pass (:mod:`mvpt.compare.equal_time`)."""
    from .compare import equal_time

    _, variant, loaded, animation, observers = _load(jobs[0])
    settings = [job.settings.for_observers(observers) for job in jobs]
    pairs = equal_time.halves(loaded.scene, observers, settings, seconds, animation, progress)

    def result(run):
        return _result(run.settings, variant, loaded, observers, run.images, run.stats, run.seconds)

    return [_combine_halves(result(a), result(b)) for a, b in pairs]


def _combine_halves(a: RenderResult, b: RenderResult) -> RenderResult:
    from .compare.equal_time import halves_rmse

    images = {n: 0.5 * (a.images[n] + b.images[n]) for n in a.images}
    stats = dict(a.stats)
    for key in ("seconds", "compile_seconds", "render_seconds", "warm_up_seconds"):
        if key in a.stats or key in b.stats:
            stats[key] = a.stats.get(key, 0.0) + b.stats.get(key, 0.0)
    stats["spp"] = {n: a.stats["spp"][n] + b.stats["spp"][n] for n in a.stats["spp"]}
    stats["halves"] = [a.stats, b.stats]
    stats["rmse_estimate"] = {n: halves_rmse(a.images[n], b.images[n]) for n in a.images}
    stats["rmse_estimate_tonemapped"] = {
        n: halves_rmse(a.images[n], b.images[n], tonemapped=True) for n in a.images
    }
    return RenderResult(observers=a.observers, images=images, stats=stats)


def render_demo(
    out_dir: str | Path = "demo-out", progress: bool = True, seconds: float | None = None
) -> RenderResult:
    """The built-in demo: ``cornell-box`` seen by a 3x3 camera grid at 256x256, the
    multi-view and the independent method at equal time, as halves.  Writes the
    multi-view render (:meth:`RenderResult.save`) and the comparison report
    (:func:`mvpt.compare.demo.write`) into ``out_dir``."""
    from .compare import demo

    seconds = demo.DEMO_SECONDS if seconds is None else seconds
    multiview, independent = render_halves_in_turn(list(demo.demo_jobs()), seconds, progress)
    multiview.save(out_dir)
    demo.write(out_dir, multiview, independent, seconds)
    return multiview
