"""The ``mvpt`` command line: a thin layer over :mod:`mvpt.api`.

Module-level imports stay light (no Mitsuba, no Dr.Jit) so that ``mvpt --help``
is fast; the backend is chosen with :func:`mvpt.backend.set_backend` before
:mod:`mvpt.api` (and with it Mitsuba) is imported inside a command.

Every :class:`~mvpt.errors.MvptError` is printed as ``mvpt: error: MESSAGE``
on one line of stderr with exit status 2; Ctrl-C exits with status 130.
"""

import dataclasses
import inspect
import json
import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer
import typer.core

from . import __version__
from .compare import CompareOptions
from .errors import MvptError
from .job import Job, load_job
from .observers import RIG_SYNTAX
from .settings import MultiviewSettings, RenderSettings, Spec, specs

#: One line on what each rig does (the syntax itself comes from RIG_SYNTAX).
RIG_DESCRIPTIONS = {
    "single": "the scene's camera alone",
    "stereo": "two eyes IOD apart; parallel, or toed in to meet at CONVERGENCE",
    "grid": "N columns x M rows, SPACING apart in the image plane; offaxis: all frame the"
    " focal plane",
    "orbit": "N cameras on an arc of DEGREES around the target",
    "sphere": "N cameras on a sphere about the target, looking at it",
    "hemisphere": "the same on the half above the target",
    "quilt": "N views left to right over a view cone (35), off-axis (light-field displays)",
    "frames": "F frames, frame i open over [i/FPS, (i+SHUTTER)/FPS] (glTF: over its"
    " animation, FPS to span it)",
}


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
  mvpt compare jobs/grid.toml --time 10
  mvpt inspect room.xml
"""

APP_EPILOG = (
    _rig_table() + "\n\nRun 'mvpt render --help' for every render option, 'mvpt scenes' for the"
    " built-in scenes."
)

RENDER_HELP = """\
Render a scene from every observer of a rig (or of a job file).

Settings come from JOB.toml if given, then the flags override them; every
flag but -D is also a job-file key (docs/options.md).  Output:
OUT/views/NAME.exr (linear RGB), OUT/views/NAME.png (sRGB preview),
OUT/contact-sheet.png and OUT/stats.json.

\b
Examples:
  mvpt render --scene cornell-box --rig stereo:0.065 --spp 64
  mvpt render --scene cornell-moving-cubes --rig frames:24:24 --time 60
  mvpt render job.toml --spp 256 --out out/final -q
  mvpt render scenes/room.xml --rig grid:4x4:0.05 --resolution 256x256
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
# Options generated from the settings' declarations (mvpt.settings)
# ---------------------------------------------------------------------------

#: Every declared option by name: the Job's, the render settings', the multi-view switches'.
OPTIONS: dict[str, Spec] = {
    s.name: s for cls in (Job, RenderSettings, MultiviewSettings) for s in specs(cls)
}


def option_help(spec: Spec) -> str:
    """A flag's help: the declaration's line, its choices where the metavar hides them,
    and its default."""
    o, text = spec.option, spec.option.help
    if o.choices and o.metavar:
        text += f" One of: {', '.join(o.choices)}."
    if spec.default_text is None or (spec.kind is bool and not o.negatable):
        return text
    return f"{text} Default: {spec.default_text}."


def _metavar(spec: Spec) -> str | None:
    o = spec.option
    if spec.kind is bool:
        return None
    return o.metavar or ("|".join(o.choices) if o.choices else None)


def _parameter(spec: Spec) -> inspect.Parameter:
    """The typer parameter of one declared option; None means "not given"."""
    o = spec.option
    decls = [spec.flag]
    if spec.kind is bool and o.negatable:
        decls = [f"{spec.flag}/--no-{spec.flag[2:]}"]
    if o.short:
        decls.insert(0, o.short)
    kind = spec.kind if spec.kind in (bool, int, float) else str
    info = typer.Option(
        *decls,
        metavar=_metavar(spec),
        help=option_help(spec),
        show_default=False,
        rich_help_panel=o.panel,
    )
    return inspect.Parameter(
        spec.name,
        inspect.Parameter.KEYWORD_ONLY,
        default=None,
        annotation=Annotated[kind | None, info],
    )


def _with_options(*names: str) -> Callable:
    """Give a command ``def f(..., **options)`` a flag for each named declared option
    (all of them, in declaration order, if none are named)."""
    chosen = [OPTIONS[n] for n in names] if names else [s for s in OPTIONS.values() if s.option.cli]

    def decorate(command: Callable) -> Callable:
        signature = inspect.signature(command)
        own = [p for p in signature.parameters.values() if p.kind is not p.VAR_KEYWORD]
        last = [p.replace(kind=p.KEYWORD_ONLY) for p in own if p.name == "define"]
        first = [p for p in own if p.name != "define"]
        params = first + [_parameter(s) for s in chosen] + last
        command.__signature__ = signature.replace(parameters=params)
        return command

    return decorate


class _PanelCommand(typer.core.TyperCommand):
    """Plain help with the options grouped in their panels (``rich_help_panel``)."""

    def format_options(self, ctx, formatter) -> None:
        arguments, panels = [], {"Options": []}
        for param in self.get_params(ctx):
            record = param.get_help_record(ctx)
            if record is None:
                continue
            if param.param_type_name == "argument":
                arguments.append(record)
            else:
                panels.setdefault(getattr(param, "rich_help_panel", None) or "Options", []).append(
                    record
                )
        if arguments:
            with formatter.section("Arguments"):
                formatter.write_dl(arguments)
        for title, records in panels.items():
            if records:
                with formatter.section(title):
                    formatter.write_dl(records)


JobFile = Annotated[
    Path | None,
    typer.Argument(
        metavar="JOB.toml",
        help="TOML job file (scene, rig, [render], [[observers]], ...); its relative"
        " paths are relative to its folder.  A scene file (.xml, .gltf, .glb, .usd,"
        " .usda, .usdc, .usdz) or a built-in scene's name here is the scene, as --scene.",
        show_default=False,
    ),
]
Defines = Annotated[
    list[str] | None,
    typer.Option(
        "-D",
        "--define",
        metavar="NAME=VALUE",
        help="Set the XML scene parameter $NAME (repeatable), like 'mitsuba -D'.",
    ),
]


def _scene_as_argument(job_file: Path | None, options: dict) -> tuple[Path | None, dict]:
    """``mvpt render scene.xml`` as ``mitsuba scene.xml``: a scene file (by its
    suffix), or a built-in scene's name that is no file, where the job file
    goes is the job's scene."""
    from .scene.loader import BUILTIN_SCENES, SCENE_FORMATS

    if job_file is None:
        return job_file, options
    builtin = str(job_file) in BUILTIN_SCENES and not job_file.exists()
    if not builtin and job_file.suffix.lower() not in SCENE_FORMATS:
        return job_file, options
    if options.get("scene") is not None:
        raise MvptError(
            f"{job_file} is a scene and --scene names another: give one of them"
            " (a job file ends in .toml)",
            key="--scene",
        )
    return None, {**options, "scene": str(job_file)}


def _job(ctx: typer.Context, job_file: Path | None, define: list[str] | None, options: dict) -> Job:
    """The job file's job (or the defaults) with the flags on top, validated."""
    if options.get("spp") is not None and options.get("time") is not None:
        raise MvptError("give either --spp N or --time SECONDS, not both", key="--spp")
    job_file, options = _scene_as_argument(job_file, options)
    job = load_job(job_file) if job_file is not None else Job()
    global_backend = (ctx.obj or {}).get("backend")
    options = {**options, "backend": options.get("backend") or global_backend}
    return job.with_overrides(params=_parse_defines(define) or None, **options).validate()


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
            metavar=_metavar(OPTIONS["backend"]),
            help=option_help(OPTIONS["backend"]) + "  For every command.",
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


@app.command(help=RENDER_HELP, epilog=_rig_table(), no_args_is_help=False, cls=_PanelCommand)
@_with_options()
def render(
    ctx: typer.Context, job_file: JobFile = None, define: Defines = None, **options: Any
) -> None:
    with _user_errors():
        job, recipe = _render_job(ctx, job_file, define, options)
        job.out = job.out_dir
        from .io.outdir import prepare_out

        prepare_out(job.out)  # before anything is rendered (or Mitsuba loaded)
        _set_backend(job.settings.backend)
        from . import api

        result = api.render(job, progress=not job.settings.quiet, checkpoints=True, recipe=recipe)
        try:
            result.save(job.out)
        except OSError as e:
            raise MvptError(
                f"--out {job.out}: cannot write the images: {e.strerror or e}"
            ) from None
        typer.echo(_summary(len(result.images), job.out, dict(result.stats or {})))
        if result.interrupted:
            passes = result.stats.get("passes")
            typer.echo(
                f"mvpt: interrupted after {passes} passes; continue with: mvpt render --resume"
                f" {job.out}",
                err=True,
            )
            raise typer.Exit(130)


#: Flags that may be given with ``--resume OUT`` alone (they do not change the job).
RESUME_FLAGS = (
    "resume", "out", "quiet", "threads", "backend", "checkpoint_every", "workers", "ray_address",
)  # fmt: skip


def _render_job(
    ctx: typer.Context, job_file: Path | None, define: list[str] | None, options: dict
) -> tuple[Job, dict]:
    """The job of ``mvpt render`` and how it was given (the checkpoints keep it):
    ``--resume OUT`` alone takes the checkpoint's (the flags of RESUME_FLAGS on top)."""
    given = {k: v for k, v in options.items() if v is not None}
    if given.get("resume") and job_file is None and not define and set(given) <= set(RESUME_FLAGS):
        from .checkpoint import read_recipe

        recipe = read_recipe(given["resume"])
        stored = recipe.get("job_file")
        job_file = Path(stored) if stored else None
        define = recipe.get("defines") or []
        options = {**{k: None for k in options}, **recipe.get("options", {}), **given}
    else:
        # (A scene given as the argument is stored as the scene it is.)
        job_file, options = _scene_as_argument(job_file, options)
        given = {k: v for k, v in options.items() if v is not None}
        stored = {k: v for k, v in given.items() if k not in ("resume", "out")}
        recipe = {
            "job_file": str(job_file.resolve()) if job_file is not None else None,
            "defines": list(define or []),
            "options": stored,
        }
    return _job(ctx, job_file, define, options), recipe


INSPECT_HELP = """\
Print what a scene would render, without rendering it: its cameras (film,
field of view, lens, shutter, pixel filter), lights, materials (BSDF types
per shape, triangles), animation and time range, and what mvpt does not
take from the file and does instead (the fallbacks a render warns about).
"""


@app.command("inspect", help=INSPECT_HELP, short_help="Print what a scene would render.")
@_with_options("envmap", "animation_name")
def inspect_scene(
    ctx: typer.Context,
    scene: Annotated[
        str,
        typer.Argument(
            metavar="SCENE",
            help="A scene file (Mitsuba .xml, glTF, USD) or a built-in scene name.",
        ),
    ],
    as_json: Annotated[
        bool, typer.Option("--json", help="Print the summary as JSON (the same fields).")
    ] = False,
    define: Defines = None,
    **options: Any,
) -> None:
    with _user_errors():
        _set_backend((ctx.obj or {}).get("backend"))
        from .scene.inspect import format_summary, summary
        from .scene.loader import ImportOptions, load_scene

        imports = ImportOptions(options["animation_name"], options["envmap"])
        data = summary(load_scene(scene, _parse_defines(define) or None, imports))
        typer.echo(json.dumps(data, indent=2) if as_json else format_summary(data))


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
@_with_options("quiet")
def demo(
    ctx: typer.Context,
    out: Annotated[str, typer.Option("--out", metavar="DIR", help="Output folder.")] = "demo-out",
    **options: Any,
) -> None:
    with _user_errors():
        _set_backend((ctx.obj or {}).get("backend"))
        from . import api

        written = api.render_demo(out, progress=not options["quiet"])
        files = _written_files(written, out)
        typer.echo(f"demo written to {out}" + (":" if files else ""))
        for f in files:
            typer.echo(f"  {f}")


#: CompareOptions' defaults, for the help of the flags that set them.
_COMPARE = {f.name: f.default for f in dataclasses.fields(CompareOptions)}


def _on(value: bool) -> str:
    return "on" if value else "off"


COMPARE_HELP = """\
Does it help on my scene?  Render the job at equal wall time with Mitsuba's
'path' (its better sampler of multijitter and ldsampler), the independent and
the multi-view method; measure their errors against a reference (a long
independent render, cached by a hash of the job under $MVPT_CACHE or
~/.cache/mvpt, or --reference DIR) and write OUT/report.html (one
self-contained page), OUT/summary.json, OUT/summary.md, plots and the images.
"""


@app.command(
    help=COMPARE_HELP, short_help="Equal-time comparison with an HTML report.", cls=_PanelCommand
)
@_with_options(
    "scene", "envmap", "animation_name", "rig", "target", "resolution", "max_depth", "seed", "quiet"
)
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
        float | None,
        typer.Option(
            "--reference-factor",
            metavar="F",
            help=f"Reference time = F x SECONDS (default {_COMPARE['reference_factor']:g}).",
        ),
    ] = None,
    curves: Annotated[
        bool | None,
        typer.Option(
            "--curves/--no-curves",
            help="Also render at SECONDS/4 and SECONDS/2 for the convergence plot"
            f" (default {_on(_COMPARE['curves'])}).",
        ),
    ] = None,
    cache: Annotated[
        bool | None,
        typer.Option(
            "--cache/--no-cache",
            help=f"Reuse and store references in the cache (default {_on(_COMPARE['use_cache'])}).",
        ),
    ] = None,
    adaptive: Annotated[
        bool | None,
        typer.Option("--adaptive", help="Also compare the adaptive multi-view method."),
    ] = None,
    repeats: Annotated[
        int | None,
        typer.Option(
            "--repeats",
            metavar="R",
            help="Render every method R times at SECONDS and report the mean errors (one"
            " render's MSE is noisy where fireflies are; default"
            f" {_COMPARE['repeats']}).",
        ),
    ] = None,
    denoise: Annotated[
        bool | None,
        typer.Option(
            "--denoise/--no-denoise",
            help="Also measure every method after denoising with Open Image Denoise, and"
            f" HDR-FLIP (default {_on(_COMPARE['denoise'])}).",
        ),
    ] = None,
    out: Annotated[
        str | None,
        typer.Option("--out", metavar="DIR", help="Output folder (default out/compare-SCENE)."),
    ] = None,
    define: Defines = None,
    **options: Any,
) -> None:
    with _user_errors():
        job = _job(ctx, job_file, define, options)
        _set_backend(job.settings.backend)
        from .compare import compare as run_compare

        given = {
            "seconds": time,
            "out": out,
            "reference_dir": reference,
            "reference_spp": reference_spp,
            "reference_factor": reference_factor,
            "curves": curves,
            "adaptive": adaptive,
            "use_cache": cache,
            "repeats": repeats,
            "denoise": denoise,
        }
        compare_options = CompareOptions(**{k: v for k, v in given.items() if v is not None})
        log = {"log": _silent} if job.settings.quiet else {}
        summary = run_compare(job, compare_options, **log)
        for key, m in summary["methods"].items():
            line = f"{m['label']}: RMSE {m['rmse']:.4g}"
            if key != "path":
                line += f", speed-up over path {m['speedup']:.2f}x"
            typer.echo(line)


def _silent(message: str) -> None:
    pass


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
