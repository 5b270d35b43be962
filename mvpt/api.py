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

import re
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from . import backend
from .errors import MvptError
from .job import Job
from .observers import Observer, validate_observers


@dataclass
class RenderResult:
    observers: list[Observer]
    images: dict[str, np.ndarray]
    stats: dict
    #: Adaptive renders: {"samples": {name: (H, W)}, "error": {name: (H, W)}}.
    maps: dict | None = None

    def save_movie(self, path: Path) -> Path | None:
        """An MP4 of the frames, in order, for frame sequences; None otherwise."""
        fps = _frame_rate(self.observers)
        if fps is None:
            return None
        from .io import write_mp4

        return write_mp4(path, [self.images[o.name] for o in self.observers], fps)

    def save(self, out_dir: str | Path) -> list[Path]:
        """Write OUT/views/NAME.{exr,png}, OUT/contact-sheet.png, OUT/stats.json, and for
        frame sequences OUT/movie.mp4, for adaptive renders OUT/adaptive/."""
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
        written += [sheet, stats_path]
        movie = self.save_movie(out / "movie.mp4")
        if movie is not None:
            written.append(movie)
        if self.maps:
            written += save_adaptive_maps(out / "adaptive", self.maps)
        return written


def _frame_rate(observers: list[Observer]) -> float | None:
    """Frames per second if the observers are the frames of one sequence (frames rig)."""
    if len(observers) < 2 or not all(re.search(r"-frame\d{4}$", o.name) for o in observers):
        return None
    step = observers[1].t0 - observers[0].t0
    return 1.0 / step if step > 0 else None


def save_adaptive_maps(folder: Path, maps: dict) -> list[Path]:
    """Per view: NAME-samples.png (native samples per pixel, colour scale) and
    NAME-error.exr (the relative error estimate that drove the map)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .io import write_exr

    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name, counts in maps["samples"].items():
        h, w = counts.shape
        fig, ax = plt.subplots(figsize=(4.5, 4.5 * h / w + 0.3), dpi=100)
        im = ax.imshow(counts, cmap="viridis", interpolation="nearest")
        ax.set_title(f"{name}: native samples per pixel", fontsize=9)
        ax.axis("off")
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
        path = folder / f"{name}-samples.png"
        fig.savefig(path, bbox_inches="tight")
        plt.close(fig)
        err = folder / f"{name}-error.exr"
        write_exr(err, maps["error"][name].astype(np.float32))
        written += [path, err]
    return written


def resolve_observers(job: Job, cameras: list[Observer], animation=None) -> list[Observer]:
    """Explicit observers, else the rig around the scene camera, else the scene cameras."""
    if job.observers:
        observers = list(job.observers)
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
        observers = rig.build(cameras[0], path) if rig else list(cameras)
    if job.resolution is not None:
        w, h = job.resolution
        observers = [replace(o, width=w, height=h) for o in observers]
    if job.pixel_filter is not None:
        observers = [replace(o, pixel_filter=job.pixel_filter) for o in observers]
    return validate_observers(observers)


def _load(job: Job):
    """(settings, Mitsuba variant, loaded scene, animation, observers) of a job;
    the settings' method is "independent" or "multiview" ("auto" resolved)."""
    settings = job.validate().settings
    variant = backend.set_backend(settings.backend)
    if settings.threads is not None:
        import drjit

        drjit.set_thread_count(settings.threads)
    from .scene.loader import load_scene

    loaded = load_scene(job.scene, job.params)
    # The job file's animation replaces the built-in scene's own.
    animation = job.animation or loaded.animation
    observers = resolve_observers(job, loaded.cameras, animation)
    return settings.for_observers(observers), variant, loaded, animation, observers


def _result(settings, variant, loaded, observers, images, stats, seconds) -> RenderResult:
    """The RenderResult of one finished render: images and the stats of stats.json."""
    maps = stats.pop("_maps", None)
    stats.pop("_weight_sums", None)  # per-pixel arrays, for tests
    native = sum(o.pixel_count * stats["spp"][o.name] for o in observers)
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
        "resolution": {o.name: [o.width, o.height] for o in observers},
        **stats,
        "native_samples": native,
        "seconds": seconds,
        "msamples_per_s": native / seconds / 1e6 if seconds > 0 else 0.0,
    }
    return RenderResult(observers=observers, images=images, stats=stats, maps=maps)


def _multiview_options(settings) -> dict:
    """The multi-view method's switches, defaults filled in (stats.json)."""
    return {"multiview": asdict(settings.multiview)}


def render(job: Job, progress: bool | None = None) -> RenderResult:
    """Render ``job`` with its method; returns images (linear RGB) and stats."""
    from .integrators import render_job

    settings, variant, loaded, animation, observers = _load(job)
    show = (not settings.quiet) if progress is None else progress
    t_start = time.perf_counter()
    images, stats = render_job(
        loaded.scene, observers, settings, progress=show, animation=animation
    )
    seconds = time.perf_counter() - t_start
    return _result(settings, variant, loaded, observers, images, stats, seconds)


def render_halves(job: Job, seconds: float, progress: bool = False) -> RenderResult:
    """Render ``job`` for ``seconds`` as two independent halves (seeds s and s + 1).

    The image is the mean of the halves; for an unbiased estimator the
    per-pixel variance of that mean is E[(h1 - h2)^2] / 4, so
    ``stats["rmse_estimate"]`` (per view) measures the error without a reference.
    """
    return render_halves_in_turn([job], seconds, progress)[0]


def render_halves_in_turn(
    jobs: list[Job], seconds: float, progress: bool = False
) -> list[RenderResult]:
    """:func:`render_halves` of jobs that differ only in their settings (the
    scene, rig and observers of the first), all halves rendered in turn, a
    pass of each at a time (:func:`mvpt.integrators.render_interleaved`):
    every job gets its ``seconds`` under the same machine load."""
    from .integrators import render_interleaved

    _, variant, loaded, animation, observers = _load(jobs[0])
    halves = [
        replace(job.settings, time=seconds / 2, seed=job.settings.seed + i).validate()
        for job in jobs
        for i in range(2)
    ]
    # One untimed pass of each job first: the JIT compiles its kernels there,
    # not inside the timed budget (a fused multi-view kernel of a 3x3 rig takes
    # 2-3 s to compile).  The demo on a cold kernel cache: multi-view 8 spp
    # and an MSE ratio of 0.65 without it, 20 spp and 1.88 with it, 28 spp and
    # 4.34 once every kernel is cached (the rest: kernels compiled for pass
    # sizes the warm-up does not have; the sampler's sample count is a literal).
    warm_up = [replace(h, time=1e-6) for h in halves[::2]]
    render_interleaved(loaded.scene, observers, warm_up, animation)
    done = render_interleaved(loaded.scene, observers, halves, animation, progress)
    each = [
        _result(s, variant, loaded, observers, images, stats, stats["seconds"])
        for s, (images, stats) in zip(halves, done, strict=True)
    ]
    return [_combine_halves(a, b) for a, b in zip(each[::2], each[1::2], strict=True)]


def _combine_halves(a: RenderResult, b: RenderResult) -> RenderResult:
    images = {n: 0.5 * (a.images[n] + b.images[n]) for n in a.images}
    rmse = {n: float(np.sqrt(np.mean((a.images[n] - b.images[n]) ** 2) / 4.0)) for n in a.images}

    # The same after a fixed tone map (clip to [0, 1], gamma 2.2): approximate,
    # since the tone map is not linear, but insensitive to fireflies.
    def tone(x):
        return np.clip(x, 0.0, 1.0) ** (1 / 2.2)

    rmse_tm = {
        n: float(np.sqrt(np.mean((tone(a.images[n]) - tone(b.images[n])) ** 2) / 4.0))
        for n in a.images
    }
    stats = dict(a.stats)
    stats["seconds"] = a.stats["seconds"] + b.stats["seconds"]
    stats["spp"] = {n: a.stats["spp"][n] + b.stats["spp"][n] for n in a.stats["spp"]}
    stats["halves"] = [a.stats, b.stats]
    stats["rmse_estimate"] = rmse
    stats["rmse_estimate_tonemapped"] = rmse_tm
    return RenderResult(observers=a.observers, images=images, stats=stats)


DEMO_SECONDS = 20.0


def render_demo(
    out_dir: str | Path = "demo-out", progress: bool = True, seconds: float = DEMO_SECONDS
) -> RenderResult:
    """The built-in demo: ``cornell-box`` seen by a 3x3 camera grid at 256x256.

    Renders the multi-view method and, for the same wall time, the independent
    method (in turn, a pass of each at a time: the same machine load); writes
    the multi-view views plus ``comparison.png`` (the centre view, independent |
    multi-view) and ``comparison.md`` / ``comparison.json`` (RMSE per view,
    estimated from two independent halves of each render).
    """
    from .io import to_srgb8, write_stats

    job = Job(scene="cornell-box", rig="grid:3x3:0.05", resolution=(256, 256))
    job.settings.method = "multiview"
    independent_job = replace(job, settings=replace(job.settings, method="independent"))
    multiview, independent = render_halves_in_turn([job, independent_job], seconds, progress)
    multiview.save(out_dir)
    out = Path(out_dir)
    rows = []
    for o in multiview.observers:
        ri = independent.stats["rmse_estimate"][o.name]
        rm = multiview.stats["rmse_estimate"][o.name]
        ti = independent.stats["rmse_estimate_tonemapped"][o.name]
        tm = multiview.stats["rmse_estimate_tonemapped"][o.name]
        rows.append(
            {
                "view": o.name,
                "rmse_independent": ri,
                "rmse_multiview": rm,
                "mse_ratio": (ri / rm) ** 2 if rm > 0 else float("inf"),
                "mse_ratio_tonemapped": (ti / tm) ** 2 if tm > 0 else float("inf"),
                "spp_independent": independent.stats["spp"][o.name],
                "spp_multiview": multiview.stats["spp"][o.name],
            }
        )
    centre = multiview.observers[len(multiview.observers) // 2].name
    from PIL import Image

    side = np.concatenate(
        [to_srgb8(independent.images[centre]), to_srgb8(multiview.images[centre])], axis=1
    )
    picture = Image.fromarray(side)
    from PIL import ImageDraw

    draw = ImageDraw.Draw(picture)
    width = side.shape[1] // 2
    for i, (label, result) in enumerate((("independent", independent), ("multi-view", multiview))):
        spp = result.stats["spp"][centre]
        draw.text((i * width + 6, 4), f"{label}, {seconds:g} s, {spp:.0f} spp", fill=(255, 255, 0))
    picture.save(out / "comparison.png")
    lines = [
        f"# Equal-time comparison: cornell-box, grid:3x3:0.05, 256x256, {seconds:g} s per method",
        "",
        "RMSE of linear radiance, estimated from two independent halves of each render",
        "(sqrt(mean((h1 - h2)^2) / 4); valid for unbiased estimators, no reference needed).",
        "MSE ratio = independent / multiview = the time-to-equal-quality speed-up; the",
        "tone-mapped ratio (clip to [0, 1], gamma 2.2) is approximate and ignores fireflies.",
        "",
        "| view | spp independent | spp multiview (native) | RMSE independent | RMSE multiview"
        " | MSE ratio | MSE ratio, tone-mapped |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['view']} | {r['spp_independent']:.0f} | {r['spp_multiview']:.0f} |"
            f" {r['rmse_independent']:.5f} | {r['rmse_multiview']:.5f} | {r['mse_ratio']:.2f} |"
            f" {r['mse_ratio_tonemapped']:.2f} |"
        )
    mean_ratio = float(np.mean([r["mse_ratio"] for r in rows]))
    mean_tm = float(np.mean([r["mse_ratio_tonemapped"] for r in rows]))
    lines += [
        "",
        f"Mean MSE ratio over views: {mean_ratio:.2f} (tone-mapped: {mean_tm:.2f})",
        "",
    ]
    (out / "comparison.md").write_text("\n".join(lines))
    write_stats(
        out / "comparison.json",
        {
            "seconds_per_method": seconds,
            "views": rows,
            "mean_mse_ratio": mean_ratio,
            "mean_mse_ratio_tonemapped": mean_tm,
        },
    )
    return multiview
