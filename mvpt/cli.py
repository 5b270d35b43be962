"""The ``mvpt`` command line: a thin layer over :mod:`mvpt.api`.

Module-level imports stay light (no Mitsuba, no Dr.Jit) so that ``mvpt --help``
is fast; the backend is chosen with :func:`mvpt.backend.set_backend` before
:mod:`mvpt.api` (and with it Mitsuba) is imported inside a command.

Every :class:`~mvpt.errors.MvptError` is printed as ``mvpt: error: MESSAGE``
on one line of stderr with exit status 2; Ctrl-C exits with status 130.
"""

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer

from . import __version__
from .errors import MvptError
from .observers import RIG_SYNTAX

#: One line on what each rig does (the syntax itself comes from RIG_SYNTAX).
RIG_DESCRIPTIONS = {
    "single": "the scene's camera alone",
    "stereo": "two eyes IOD apart; parallel, or toed in to meet at CONVERGENCE",
    "grid": "N columns x M rows, SPACING apart in the image plane",
    "orbit": "N cameras on an arc of DEGREES around the target",
    "frames": "F frames, frame i open over [i/FPS, (i+SHUTTER)/FPS]",
}

RIG_LIST = ", ".join(RIG_SYNTAX.values())


def _rig_table() -> str:
    width = max(len(s) for s in RIG_SYNTAX.values())
    lines = [
        f"  {syntax:<{width}}  {RIG_DESCRIPTIONS.get(kind, '')}".rstrip()
        for kind, syntax in RIG_SYNTAX.items()
    ]
    return "\b\nRigs (--rig SPEC, distances in scene units):\n" + "\n".join(lines)


APP_HELP = """\
mvpt renders many views of one scene -- stereo pairs, light-field camera
grids, turntables, animation frames -- with a Mitsuba 3 path tracer.  Give a
built-in scene or a Mitsuba XML file, a camera rig around the scene's camera
and a sample budget; mvpt writes an EXR and a PNG per view, a contact sheet and
stats.json.

\b
Examples:
  mvpt render --scene cornell-box --rig grid:3x3:0.05 --spp 64
  mvpt render --scene room.xml -D spp=64 -D light=2.5 --rig stereo:0.065
  mvpt render jobs/grid.toml --method independent --out out/grid
"""

APP_EPILOG = (
    _rig_table() + "\n\nRun 'mvpt render --help' for every render option, 'mvpt scenes' for the"
    " built-in scenes."
)

RENDER_HELP = """\
Render a scene from every observer of a rig (or of a job file).

Settings come from JOB.toml if given, then the flags override them.  Output:
OUT/views/NAME.exr (linear RGB), OUT/views/NAME.png (sRGB preview),
OUT/contact-sheet.png and OUT/stats.json.
"""

app = typer.Typer(
    name="mvpt",
    help=APP_HELP,
    epilog=APP_EPILOG,
    rich_markup_mode=None,
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100},
)


# ---------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------


def _report(message: str) -> None:
    typer.echo("mvpt: error: " + " ".join(message.splitlines()), err=True)


@contextmanager
def _user_errors() -> Iterator[None]:
    """Turn MvptError into one stderr line and exit 2; Ctrl-C into exit 130."""
    try:
        yield
    except MvptError as e:
        _report(str(e))
        raise typer.Exit(2) from None
    except KeyboardInterrupt:
        typer.echo("mvpt: interrupted", err=True)
        raise typer.Exit(130) from None


def _set_backend(name: str | None) -> None:
    from . import backend

    backend.set_backend(name)


def _parse_defines(defines: list[str] | None) -> dict[str, str]:
    params: dict[str, str] = {}
    for item in defines or []:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise MvptError(f"expected NAME=VALUE, got {item!r}", key="-D")
        params[name.strip()] = value
    return params


def _summary(views: int, out_dir: str, stats: dict) -> str:
    line = f"wrote {views} view{'' if views == 1 else 's'} to {out_dir}"
    seconds = stats.get("seconds")
    if isinstance(seconds, int | float):
        line += f" in {seconds:.1f} s"
    rate = stats.get("msamples_per_s")
    if isinstance(rate, int | float):
        line += f" ({rate:.2f} Msamples/s)"
    return line


def _written_files(written: Any, out_dir: str) -> list[str]:
    """What render_demo reports it wrote, else the files now under out_dir."""
    if isinstance(written, dict):
        return [f"{k}: {v}" for k, v in written.items()]
    if isinstance(written, list | tuple):
        return [str(p) for p in written]
    found = []
    for root, _dirs, files in os.walk(out_dir):
        found += [os.path.join(root, f) for f in files]
    return sorted(found)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"mvpt {__version__}")
        raise typer.Exit()


# ---------------------------------------------------------------------------
# Commands
# ---------------------------------------------------------------------------


@app.callback()
def _root(
    ctx: typer.Context,
    backend: Annotated[
        str | None,
        typer.Option(
            "--backend",
            metavar="llvm|cuda",
            help="Dr.Jit backend for every command: llvm (CPU, the default, or $MVPT_BACKEND)"
            " or cuda (NVIDIA GPU).",
        ),
    ] = None,
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
) -> None:
    ctx.obj = {"backend": backend}


@app.command(help=RENDER_HELP, epilog=_rig_table(), no_args_is_help=False)
def render(
    ctx: typer.Context,
    job_file: Annotated[
        Path | None,
        typer.Argument(
            metavar="JOB.toml",
            help="TOML job file (scene, rig, [render], [[observers]], ...); its relative"
            " paths are relative to its folder.",
            show_default=False,
        ),
    ] = None,
    scene: Annotated[
        str | None,
        typer.Option(
            "--scene",
            metavar="NAME|FILE.xml",
            help="Built-in scene name (see 'mvpt scenes'; default cornell-box) or a Mitsuba"
            " XML file.",
        ),
    ] = None,
    rig: Annotated[
        str | None,
        typer.Option(
            "--rig",
            metavar="SPEC",
            help=f"Camera rig around the scene's camera, one of: {RIG_LIST}."
            " Example: grid:3x3:0.05.  Default: the scene's own camera(s).",
        ),
    ] = None,
    method: Annotated[
        str | None,
        typer.Option(
            "--method",
            metavar="independent|multiview",
            help="independent: one path per sample per view (default); multiview: paths"
            " shared between views.",
        ),
    ] = None,
    spp: Annotated[
        int | None,
        typer.Option("--spp", metavar="N", help="Samples per pixel per view, N >= 1 (default 16)."),
    ] = None,
    time: Annotated[
        float | None,
        typer.Option(
            "--time",
            metavar="SECONDS",
            help="Render for this many seconds instead of a fixed --spp.",
        ),
    ] = None,
    resolution: Annotated[
        str | None,
        typer.Option(
            "--resolution",
            metavar="WxH",
            help="Film size of every view in pixels, e.g. 256x256.",
        ),
    ] = None,
    max_depth: Annotated[
        int | None,
        typer.Option(
            "--max-depth", metavar="D", help="Longest path in bounces, D >= 1 (default 8)."
        ),
    ] = None,
    pixel_filter: Annotated[
        str | None,
        typer.Option(
            "--pixel-filter",
            metavar="box|tent",
            help="Pixel filter of every view: box (default) or tent (radius 1 pixel, as the"
            " paper uses for motion blur).",
        ),
    ] = None,
    seed: Annotated[
        int | None,
        typer.Option("--seed", metavar="S", help="Random seed, a whole number >= 0 (default 0)."),
    ] = None,
    sampler: Annotated[
        str | None,
        typer.Option(
            "--sampler",
            metavar="NAME",
            help="Mitsuba sampler: independent, stratified, multijitter (default), orthogonal"
            " or ldsampler.",
        ),
    ] = None,
    backend: Annotated[
        str | None,
        typer.Option(
            "--backend",
            metavar="llvm|cuda",
            help="Dr.Jit backend: llvm (CPU, default) or cuda (NVIDIA GPU).",
        ),
    ] = None,
    out: Annotated[
        str | None,
        typer.Option(
            "--out",
            metavar="DIR",
            help="Output folder (default: the job file's 'out', else out/SCENE).",
        ),
    ] = None,
    quiet: Annotated[
        bool, typer.Option("--quiet", "-q", help="No progress bar; only the summary line.")
    ] = False,
    adaptive: Annotated[
        bool | None,
        typer.Option(
            "--adaptive/--no-adaptive",
            help="Adaptive sampling: two uniform pilot passes, then native samples where the"
            " estimated error is (all views' pixels at once).  Stops at --spp (on average),"
            " --time or --target-error.",
        ),
    ] = None,
    target_error: Annotated[
        float | None,
        typer.Option(
            "--target-error",
            metavar="E",
            help="With --adaptive: stop once the mean relative error estimate is below E"
            " (e.g. 0.02).",
        ),
    ] = None,
    control_variate: Annotated[
        bool | None,
        typer.Option(
            "--control-variate/--no-control-variate",
            help="Correct each pixel by how far its sum of sample weights fell from its"
            " expectation, with the other half-render's radiance (unbiased).  It removes"
            " the noise in how many shared samples land in a pixel (multiview) and of the"
            " tent filter's splats, but needs two independent half-renders: in --spp mode"
            " such renders run in two large passes (and a small remainder).  Default: on"
            " for --adaptive and for motion, off for static scenes, whose film points then"
            " follow one sequence over the whole render (less noise at edges).",
        ),
    ] = None,
    emitter_control_variate: Annotated[
        bool | None,
        typer.Option(
            "--emitter-cv/--no-emitter-cv",
            help="Where --control-variate is off and --seen-emission is 0: correct the"
            " pixels inside a light seen"
            " directly by how far their sample weights fell from their expectation, times"
            " the light's radiance, found by one ray through each pixel corner (fixed by"
            " the scene and the cameras, so unbiased; default on).  It removes the noise"
            " in how many shared samples land inside a light (multiview).",
        ),
    ] = None,
    film_strata: Annotated[
        str | None,
        typer.Option(
            "--film-strata",
            metavar="MODE",
            help="How film points are stratified over all the passes of a render (the"
            " --sampler stratifies within one pass; time-budget and multi-view renders run"
            " many): 'shared' (default) gives all the pixels of a view one randomly shifted"
            " Sobol pattern (one per half-render with --control-variate), so that the"
            " samples another view shifts into a pixel are a whole, shifted copy of that"
            " pattern; 'per-pixel' shifts it per pixel (errors uncorrelated between"
            " pixels); 'off' leaves it to the sampler.",
        ),
    ] = None,
    vertex_strata: Annotated[
        bool | None,
        typer.Option(
            "--vertex-strata/--no-vertex-strata",
            help="Take the light, bounce and lobe samples at each path's first vertex (the"
            " camera ray's hit; multiview's shared vertex, with its choice of member) from"
            " the same Sobol points as the film points, scrambled per pixel: stratified"
            " over all the passes and"
            " jointly with the film point, so that the part of a pixel that another view"
            " receives is well spread too (unbiased; default on; needs --film-strata on)."
            "  Off: the --sampler's, stratified within one pass.",
        ),
    ] = None,
    seen_emission: Annotated[
        float | None,
        typer.Option(
            "--seen-emission",
            metavar="SHARE",
            help="Estimate the emission seen directly (a camera ray's first hit) on its own,"
            " with camera rays only, and the light reflected with the paths (unbiased):"
            " SHARE of the render's time (with --time; with --spp, SHARE times the path"
            " samples) goes to camera rays in the pixels that a light's edge may cross"
            " (found by rays through the pixel corners), one per pass to the others."
            "  Static scenes without --adaptive; 0 leaves it to the paths.  Default 0.03.",
        ),
    ] = None,
    share: Annotated[
        bool | None,
        typer.Option(
            "--share/--no-share",
            help="multiview: share paths between views (default on; off = independent"
            " method in distribution).",
        ),
    ] = None,
    jacobian_selection: Annotated[
        bool | None,
        typer.Option(
            "--jacobian-selection/--no-jacobian-selection",
            help="multiview: roulette on the shift's Jacobian, paper eq. 13 (default off: the"
            " unbiased weight bounds every contribution by the native estimate).",
        ),
    ] = None,
    material_selection: Annotated[
        bool | None,
        typer.Option(
            "--material-selection/--no-material-selection",
            help="multiview: roulette on the BSDF lobe overlap, paper eqs. 15-17 (default off:"
            " the mixture bounce already bounds each view's BSDF weight; measured better off).",
        ),
    ] = None,
    unshared_paths: Annotated[
        bool | None,
        typer.Option(
            "--unshared-paths/--no-unshared-paths",
            help="multiview: more paths, by the independent method, in the pixels that see a"
            " surface it cannot share (a delta lobe, or glossy with alpha < 0.05; job key"
            " unshared_alpha); default on.",
        ),
    ] = None,
    view_patterns: Annotated[
        bool | None,
        typer.Option(
            "--view-patterns/--no-view-patterns",
            help="multiview: the shared vertex's bounce and light samples from one pattern per"
            " pass, the same in every pixel of the rig: lower error per pixel, but neighbouring"
            " pixels err alike (worse over blocks of pixels, for denoisers and in animation);"
            " default off.",
        ),
    ] = None,
    share_emitters: Annotated[
        bool | None,
        typer.Option(
            "--share-emitters/--no-share-emitters",
            help="multiview: share points on emitters seen directly (default on; off is the"
            " teaching code's rule).",
        ),
    ] = None,
    merge_coincident: Annotated[
        bool | None,
        typer.Option(
            "--merge-coincident/--no-merge-coincident",
            help="multiview, animations: frames of one still camera whose shutters are open"
            " at a time t are one camera there: one path per pixel, added to each open"
            " frame (default on; off: each frame traced and shifted like any view).",
        ),
    ] = None,
    weights: Annotated[
        str | None,
        typer.Option(
            "--weights",
            metavar="unbiased|paper|selected",
            help="multiview MIS weights: unbiased (default), or the biased approximations"
            " 'paper' (eq. 19, no visibility in the denominator) and 'selected' (sum over"
            " the selected views only), for studies.",
        ),
    ] = None,
    define: Annotated[
        list[str] | None,
        typer.Option(
            "-D",
            "--define",
            metavar="NAME=VALUE",
            help="Set the XML scene parameter $NAME (repeatable), like 'mitsuba -D'.",
        ),
    ] = None,
) -> None:
    from .job import Job, load_job

    with _user_errors():
        if spp is not None and time is not None:
            raise MvptError("give either --spp N or --time SECONDS, not both", key="--spp")
        job = load_job(job_file) if job_file is not None else Job()
        global_backend = (ctx.obj or {}).get("backend")
        job = job.with_overrides(
            scene=scene,
            rig=rig,
            method=method,
            spp=spp,
            time=time,
            resolution=resolution,
            pixel_filter=pixel_filter,
            max_depth=max_depth,
            seed=seed,
            sampler=sampler,
            backend=backend or global_backend,
            out=out,
            params=_parse_defines(define) or None,
            quiet=quiet or None,
            adaptive=adaptive,
            target_error=target_error,
            control_variate=control_variate,
            emitter_control_variate=emitter_control_variate,
            film_strata=film_strata,
            vertex_strata=vertex_strata,
            seen_emission=seen_emission,
        )
        study = {
            "share": share,
            "jacobian_selection": jacobian_selection,
            "material_selection": material_selection,
            "share_emitters": share_emitters,
            "unshared_paths": unshared_paths,
            "view_patterns": view_patterns,
            "merge_coincident": merge_coincident,
            "weights": weights,
        }
        job.settings.multiview = job.settings.multiview | {
            k: v for k, v in study.items() if v is not None
        }
        job.validate()
        out_dir = job.out or os.path.join("out", job.scene_stem)
        job.out = out_dir

        _set_backend(job.settings.backend)
        from . import api

        result = api.render(job, progress=not quiet)
        result.save(out_dir)
        typer.echo(_summary(len(result.images), out_dir, dict(result.stats or {})))


@app.command(
    help='List the built-in scenes (usable as --scene NAME, or scene = "NAME" in a job file).',
    short_help="List the built-in scenes.",
)
def scenes() -> None:
    from .scene.builtin import BUILTIN_SCENES

    width = max(len(name) for name in BUILTIN_SCENES)
    for s in BUILTIN_SCENES.values():
        typer.echo(f"{s.name:<{width}}  {s.description}")


@app.command(
    help="Render a small demonstration (several rigs of the built-in scenes) into DIR and"
    " list the files written.",
    short_help="Render a small demonstration into DIR.",
)
def demo(
    ctx: typer.Context,
    out: Annotated[str, typer.Option("--out", metavar="DIR", help="Output folder.")] = "demo-out",
) -> None:
    with _user_errors():
        _set_backend((ctx.obj or {}).get("backend"))
        from . import api

        written = api.render_demo(out, progress=True)
        files = _written_files(written, out)
        typer.echo(f"demo written to {out}" + (":" if files else ""))
        for f in files:
            typer.echo(f"  {f}")


COMPARE_HELP = """\
Does it help on my scene?  Render the job at equal wall time with Mitsuba's
'path' (its better sampler of multijitter and ldsampler), the independent and
the multi-view method; measure their errors against a reference (a long
independent render, cached by a hash of the job under $MVPT_CACHE or
~/.cache/mvpt, or --reference DIR) and write OUT/report.html (one
self-contained page), OUT/summary.json, OUT/summary.md, plots and the images.
"""


@app.command(help=COMPARE_HELP, short_help="Equal-time comparison with an HTML report.")
def compare(
    ctx: typer.Context,
    job_file: Annotated[
        Path | None,
        typer.Argument(
            metavar="JOB.toml", help="TOML job file (as for 'mvpt render').", show_default=False
        ),
    ] = None,
    time: Annotated[
        float | None,
        typer.Option(
            "--time",
            metavar="SECONDS",
            help="Equal wall time per method (default: the job's render.time).",
        ),
    ] = None,
    reference: Annotated[
        str | None,
        typer.Option(
            "--reference",
            metavar="DIR",
            help="Use this reference (a folder from an earlier compare, OUT/reference,"
            " or an 'mvpt render' output) instead of rendering one.",
        ),
    ] = None,
    reference_spp: Annotated[
        int | None,
        typer.Option(
            "--reference-spp",
            metavar="N",
            help="Render the reference with N spp (two halves) instead of for"
            " --reference-factor x SECONDS.",
        ),
    ] = None,
    reference_factor: Annotated[
        float,
        typer.Option("--reference-factor", metavar="F", help="Reference time = F x SECONDS."),
    ] = 8.0,
    curves: Annotated[
        bool,
        typer.Option(
            "--curves/--no-curves",
            help="Also render at SECONDS/4 and SECONDS/2 for the convergence plot.",
        ),
    ] = True,
    cache: Annotated[
        bool,
        typer.Option("--cache/--no-cache", help="Reuse and store references in the cache."),
    ] = True,
    adaptive: Annotated[
        bool,
        typer.Option("--adaptive", help="Also compare the adaptive multi-view method."),
    ] = False,
    scene: Annotated[
        str | None,
        typer.Option("--scene", metavar="NAME|FILE.xml", help="Built-in scene or XML file."),
    ] = None,
    rig: Annotated[
        str | None, typer.Option("--rig", metavar="SPEC", help=f"Camera rig: {RIG_LIST}.")
    ] = None,
    resolution: Annotated[
        str | None, typer.Option("--resolution", metavar="WxH", help="Film size of every view.")
    ] = None,
    max_depth: Annotated[
        int | None, typer.Option("--max-depth", metavar="D", help="Longest path in bounces.")
    ] = None,
    seed: Annotated[int | None, typer.Option("--seed", metavar="S", help="Random seed.")] = None,
    out: Annotated[
        str | None,
        typer.Option("--out", metavar="DIR", help="Output folder (default out/compare-SCENE)."),
    ] = None,
    define: Annotated[
        list[str] | None,
        typer.Option("-D", "--define", metavar="NAME=VALUE", help="XML scene parameter."),
    ] = None,
) -> None:
    from .job import Job, load_job

    with _user_errors():
        job = load_job(job_file) if job_file is not None else Job()
        job = job.with_overrides(
            scene=scene,
            rig=rig,
            resolution=resolution,
            max_depth=max_depth,
            seed=seed,
            backend=(ctx.obj or {}).get("backend"),
            params=_parse_defines(define) or None,
        )
        job.validate()
        _set_backend(job.settings.backend)
        from .compare import CompareOptions
        from .compare import compare as run_compare

        options = CompareOptions(
            seconds=time,
            out=out,
            reference_dir=reference,
            reference_spp=reference_spp,
            reference_factor=reference_factor,
            curves=curves,
            adaptive=adaptive,
            use_cache=cache,
        )
        summary = run_compare(job, options)
        for key, m in summary["methods"].items():
            line = f"{m['label']}: RMSE {m['rmse']:.4g}"
            if key != "path":
                line += f", speed-up over path {m['speedup']:.2f}x"
            typer.echo(line)


def main() -> None:
    """Entry point of the ``mvpt`` script and of ``python -m mvpt``."""
    try:
        app(prog_name="mvpt")
    except MvptError as e:  # raised outside a command (should not happen)
        _report(str(e))
        sys.exit(2)
    except KeyboardInterrupt:
        print("mvpt: interrupted", file=sys.stderr)
        sys.exit(130)
