"""Jobs: a scene, its observers and the render settings.

A job can be built in code, read from a TOML job file (:func:`load_job`) or
from CLI flags; all three end up as one :class:`Job`.  The render settings and
their keys are declared in :mod:`mvpt.settings`.

A job file looks like this (every key but ``scene`` is optional)::

    scene = "cornell-box"          # a built-in scene, or "scenes/room.xml", "shot.glb", "shot.usd"
    rig = "grid:3x3:0.05"          # see mvpt.observers.RIG_SYNTAX
    target = [0, 0.5, 0]           # what orbit, sphere, quilt ... turn about (optional)
    resolution = [256, 256]        # or "256x256"
    out = "out/grid"               # output folder
    # cameras = "transforms.json"  # or observers from a NeRF / COLMAP camera file
    # export = ["nerf", "quilt"]   # also write transforms.json, sparse/0, a quilt

    [params]                       # XML $name substitutions
    spp = "64"

    [render]                       # every key: docs/options.md
    method = "auto"                # or "independent", "multiview"
    spp = 64                       # or: time = 30.0 (seconds)
    max_depth = 8
    seed = 0
    sampler = "independent"
    backend = "llvm"               # or "cuda"
    control_variate = false        # weight-sum control variate (default: motion, adaptive)
    emitter_control_variate = true # where that is off: beta = Le inside lights
    film_strata = "shared"         # film points over all passes: shared, per-pixel, off
    vertex_strata = true           # first vertex's samples on that sequence too
    seen_emission = 0.03           # emission seen directly on its own (0: by the paths)

    [render.multiview]             # switches of the multi-view method
    weights = "unbiased"

    [[observers]]                  # explicit observers instead of a rig
    name = "left"
    origin = [0, 0, 3.9]
    target = [0, 0, 0]
    fov = 40

    [[animation]]                  # keyframed motion (see mvpt.scene.animation);
    id = "cube-translating"        # also [[deform]] meshes and [[camera_path]] keys
    keys = [ { t = 0.0 }, { t = 1.0, translate = [0.8, 0, 0] } ]

Relative paths (``scene`` files and ``out``) are relative to the job file's
folder.  Every mistake raises :class:`~mvpt.errors.MvptError` naming the key
(``render.spq``, ``observers[1].fov``) and the file.
"""

from __future__ import annotations

import difflib
import math
import os
import re
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from .errors import MvptError
from .observers import PIXEL_FILTERS, RIG_SYNTAX, Observer, Rig, validate_observers
from .scene.animation import Animation, parse_animation
from .settings import (  # noqa: F401  (re-exported: settings were defined here)
    BACKENDS,
    FILM_STRATA,
    METHODS,
    SAMPLERS,
    TUNING,
    WEIGHT_MODES,
    WORKERS,
    MultiviewSettings,
    RenderSettings,
    check,
    field_names,
    from_table,
    option,
    specs,
)
from .values import (
    as_bool,
    as_float,
    as_int,
    as_str,
    as_table,
    as_vec3,
    bad_type,
    check_keys,
    rekey,
)

_RENDER_FIELDS = field_names(RenderSettings)
#: What ``export`` can write after a render (mvpt.api.RenderResult.save).
EXPORTS = ("nerf", "colmap", "quilt")
_MULTIVIEW_FIELDS = field_names(MultiviewSettings)


@dataclass
class Job:
    """Everything needed to render: scene, observers (rig or explicit), settings.

    ``scene`` is a built-in scene name or a path to a scene file (Mitsuba XML, glTF);
    ``params`` are XML ``$name`` substitutions (like ``mitsuba -D name=value``);
    ``envmap`` and ``animation_name`` go to the importers of glTF files and USD
    stages (:class:`mvpt.scene.loader.ImportOptions`).
    Observers come from ``observers`` if given, else from the ``cameras`` file
    (:mod:`mvpt.io.cameras`), else from ``rig`` applied to the scene's camera (or
    to each of the XML file's sensors' first one), else from the scene's own
    sensors.  ``resolution`` overrides every observer's film.  ``export`` names
    what :meth:`mvpt.api.RenderResult.save` writes besides the views.
    """

    scene: str = option(
        "cornell-box",
        "Built-in scene name (see 'mvpt scenes'), a Mitsuba XML file, a glTF 2.0 file"
        " (.gltf, .glb) or a USD stage (.usd, .usda, .usdc, .usdz).",
        metavar="NAME|FILE",
    )
    params: dict[str, str] = field(default_factory=dict)
    envmap: str | None = option(
        None,
        "Environment map lighting a glTF scene or a USD stage without a dome light: a "
        "lat-long EXR or HDR image, +Y up (turned onto Z on Z-up stages).",
        metavar="FILE.exr",
        default_text="none (the file's lights only)",
    )
    animation_name: str | None = option(
        None,
        "The glTF file's animation to play, by name.",
        flag="--animation",
        metavar="NAME",
        default_text="the file's first",
    )
    rig: str | None = option(
        None,
        f"Camera rig around the scene's camera, one of: {', '.join(RIG_SYNTAX.values())}.",
        metavar="SPEC",
        default_text="the scene's own camera(s)",
    )
    target: tuple[float, float, float] | None = option(
        None,
        "The point the orbit, sphere and hemisphere rigs turn about and the quilt and "
        "off-axis grid frame (their focal plane passes through it), e.g. 0,0.5,0.",
        metavar="X,Y,Z",
        default_text="the point the camera looks at: a built-in's target, a thin lens's focus, "
        "the first hit of the centre ray, the scene's centre",
    )
    observers: list[Observer] | None = None
    cameras: str | None = option(
        None,
        "Observers from a camera file instead of a rig: a NeRF transforms.json (NeRF synthetic, "
        "nerfstudio, instant-ngp) or a COLMAP text model (cameras.txt and images.txt, or their "
        "folder).",
        metavar="FILE|DIR",
    )
    resolution: tuple[int, int] | None = option(
        None,
        "Film size of every view in pixels, e.g. 256x256.",
        metavar="WxH",
        default_text="the scene's",
    )
    pixel_filter: str | None = option(
        None,
        "Pixel filter of every view: box, tent (radius 1 pixel, for motion blur) or gaussian "
        "(Mitsuba's: stddev 0.5 pixels, or the XML film's).",
        choices=PIXEL_FILTERS,
        default_text="the observers' (box; an XML film's own)",
        panel=TUNING,
    )
    settings: RenderSettings = field(default_factory=RenderSettings)
    out: str | None = option(None, "Output folder.", metavar="DIR", default_text="out/SCENE")
    export: tuple[str, ...] | None = option(
        None,
        "Also write, comma-separated: nerf (views/transforms.json), colmap (sparse/0/*.txt), "
        "quilt (a Looking Glass quilt PNG).",
        choices=EXPORTS,
        metavar="LIST",
        default_text="none",
    )
    export_split: float | None = option(
        None,
        "With export nerf: hold out this share (between 0 and 1) of the views for testing "
        "(nerfstudio's train/val/test filename lists, transforms_{train,val,test}.json), e.g. 0.1.",
        above=0,
        metavar="SHARE",
    )
    denoise: bool = option(
        False,
        "Also write each view denoised with Open Image Denoise (albedo and normal of the"
        " first hit): views/NAME.denoised.exr and .png, a denoised contact sheet and movie.",
    )
    workers: int | None = option(
        None,
        "Render the passes in N worker processes of a local Ray instance (each with --threads"
        " Dr.Jit threads); with --ray-address, N workers on the cluster.",
        min=1,
        metavar="N",
        default_text="one process; on a cluster, one worker per --threads of its CPUs",
        panel=WORKERS,
    )
    ray_address: str | None = option(
        None,
        "Run the workers on an existing Ray cluster: the address 'ray start --head' prints"
        " (HOST:6379), or 'auto' for the cluster this machine is part of.",
        metavar="ADDRESS",
        default_text="a local Ray instance (with --workers)",
        panel=WORKERS,
    )
    #: Checkpoints: mvpt.checkpoint (docs/checkpoints.md).
    checkpoint_every: float | None = option(
        None,
        "Write OUT/checkpoint/ (the sums of the passes so far, to resume from) after a pass at"
        " most every SECONDS; 0: after every pass.",
        min=0,
        metavar="SECONDS",
        default_text="after every pass",
    )
    resume: str | None = option(
        None,
        "Continue the render whose checkpoint is in OUT/checkpoint/ (killed or interrupted) to"
        " its spp or time budget; the job is the checkpoint's, or as given (then it must be"
        " the same job).",
        metavar="OUT",
        toml=False,
    )
    #: Keyframed motion from the job file (``[[animation]]``, ``[[deform]]``,
    #: ``[[camera_path]]``); None: the scene's own (built-ins) or static.
    animation: Animation | None = None
    #: ``rig`` parsed, by :meth:`parsed_rig`.
    _rig: Rig | None = field(default=None, init=False, repr=False, compare=False)
    #: ``cameras`` read, by :meth:`camera_observers`: (path, observers).
    _cameras: tuple | None = field(default=None, init=False, repr=False, compare=False)

    def with_overrides(self, **overrides: Any) -> Job:
        """A copy with every given non-None value replaced.

        Keys are Job fields (``scene``, ``rig``, ``resolution``, ``out``,
        ``params``, ``observers``, ``settings``), RenderSettings fields
        (``spp``, ``time``, ``method``, ``seed``, ...) or MultiviewSettings
        fields (``weights``, ``share``, ...).  ``params`` are merged into the
        job's own (like ``-D`` on top of a job file); ``resolution`` may be
        ``"WxH"``; a ``rig`` drops the job's explicit observers and an ``spp``
        drops its time budget, so the override is what takes effect.
        """
        job_fields = {f.name for f in fields(Job) if f.init}
        known = job_fields | set(_RENDER_FIELDS) | set(_MULTIVIEW_FIELDS)
        unknown = [k for k in overrides if k not in known]
        if unknown:
            raise TypeError(f"Job.with_overrides() got unknown keys: {', '.join(unknown)}")
        given = {k: v for k, v in overrides.items() if v is not None}

        settings = given.pop("settings", self.settings)
        switches = {k: given.pop(k) for k in list(given) if k in _MULTIVIEW_FIELDS}
        changes = {k: given.pop(k) for k in list(given) if k in _RENDER_FIELDS}
        if "spp" in changes and "time" not in changes:
            changes["time"] = None
        if switches:
            multiview = MultiviewSettings.from_dict(changes.get("multiview", settings.multiview))
            changes["multiview"] = replace(multiview, **switches)
        job_changes: dict[str, Any] = {
            "settings": replace(settings, **changes),
            "params": dict(self.params),
        }
        if "params" in given:
            job_changes["params"].update({str(k): str(v) for k, v in given.pop("params").items()})
        if "resolution" in given:
            given["resolution"] = parse_resolution(given["resolution"])
        if "export" in given:
            given["export"] = parse_export(given["export"])
        if "target" in given:
            given["target"] = parse_target(given["target"])
        # One source of observers: a rig, a camera file or explicit observers given
        # here replaces the job's own.
        if ("rig" in given or "cameras" in given) and "observers" not in given:
            job_changes["observers"] = None
        elif self.observers is not None:
            job_changes["observers"] = list(self.observers)
        if "cameras" in given and "rig" not in given:
            job_changes["rig"] = None
        if "rig" in given and "cameras" not in given:
            job_changes["cameras"] = None
        job_changes.update(given)
        return replace(self, **job_changes)

    def parsed_rig(self) -> Rig | None:
        """``rig`` parsed and checked (once; again only if ``rig`` has changed)."""
        if self.rig is None:
            return None
        if not isinstance(self.rig, str):
            raise MvptError(f"must be a rig spec string, got {self.rig!r}", key="rig")
        if self._rig is None or self._rig.spec != self.rig:
            self._rig = Rig.parse(self.rig)
        return self._rig

    def camera_observers(self) -> list[Observer] | None:
        """The observers of the ``cameras`` file (read once; again only if it has changed)."""
        if self.cameras is None:
            return None
        if not isinstance(self.cameras, str) or not self.cameras.strip():
            raise MvptError(f"must be a file or folder path, got {self.cameras!r}", key="cameras")
        if self._cameras is None or self._cameras[0] != self.cameras:
            from .io.cameras import read_cameras

            self._cameras = (self.cameras, read_cameras(self.cameras))
        return list(self._cameras[1])

    def validate(self) -> Job:
        """Raise MvptError naming the first bad key; return self when all is well."""
        _check_scene(self.scene)
        if not isinstance(self.params, dict):
            raise MvptError(f"must be a table of NAME = VALUE, got {self.params!r}", key="params")
        for name, value in self.params.items():
            if not isinstance(value, str):
                raise MvptError(f"must be a string, got {value!r}", key=f"params.{name}")
        if self.resolution is not None:
            parse_resolution(self.resolution)
        if self.rig is not None and self.observers is not None:
            raise MvptError("give either a rig or explicit [[observers]], not both", key="rig")
        if self.cameras is not None and (self.rig is not None or self.observers is not None):
            other = "a rig" if self.rig is not None else "explicit [[observers]]"
            raise MvptError(
                f"give either a camera file or {other}, not both (drop one of them)",
                key="cameras",
            )
        rig = self.parsed_rig()
        if self.target is not None:
            parse_target(self.target)
            if rig is None or not rig.uses_target:
                raise MvptError(
                    "only the orbit, sphere, hemisphere, quilt and off-axis grid rigs take a "
                    f"target; {'rig ' + repr(self.rig) if rig else 'without a rig'} has none",
                    key="target",
                )
        if self.observers is not None and not self.observers:
            raise MvptError(
                "is empty: give at least one [[observers]] table, or a rig instead",
                key="observers",
            )
        observers = self.observers if self.observers is not None else self.camera_observers()
        if observers is not None:
            if self.resolution is not None:
                w, h = parse_resolution(self.resolution)
                observers = [o.resized(w, h) for o in observers]
            validate_observers(observers)
        if self.export is not None:
            self.export = parse_export(self.export)
        if self.export_split is not None and "nerf" not in (self.export or ()):
            raise MvptError("needs export nerf (--export nerf)", key="export_split")
        if self.export_split is not None and not 0 < self.export_split < 1:
            raise MvptError(
                f"must lie in (0, 1) (the test share), got {self.export_split!r}",
                key="export_split",
            )
        if self.ray_address is not None and not (
            isinstance(self.ray_address, str) and self.ray_address.strip()
        ):
            raise MvptError(
                f"must be a Ray address (HOST:PORT or auto), got {self.ray_address!r}",
                key="ray_address",
            )
        if self.out is not None and not (isinstance(self.out, str) and self.out.strip()):
            raise MvptError(f"must be a folder path, got {self.out!r}", key="out")
        if self.resume is not None:
            if not (isinstance(self.resume, str) and self.resume.strip()):
                raise MvptError(f"must be a folder path, got {self.resume!r}", key="resume")
            if self.out is not None and Path(self.out).resolve() != Path(self.resume).resolve():
                raise MvptError(
                    f"resumes into {self.resume}, not --out {self.out}: give one of them",
                    key="resume",
                )
        check(self)
        self.settings.validate()
        return self

    @property
    def scene_stem(self) -> str:
        """The scene's short name: the built-in name or the scene file's stem."""
        return Path(self.scene).stem if _is_scene_file(self.scene) else self.scene

    @property
    def out_dir(self) -> str:
        """Where the images go: ``out``, else the folder resumed, else ``out/SCENE``."""
        return self.out or self.resume or os.path.join("out", self.scene_stem)


def _is_scene_file(scene: str) -> bool:
    """Whether ``scene`` names a scene file by its suffix (.xml, .gltf, .glb, .usd, ...)."""
    from .scene.loader import SCENE_FORMATS

    return Path(scene).suffix.lower() in SCENE_FORMATS


def _check_scene(scene: Any) -> None:
    from .scene.builtin import BUILTIN_SCENES, get_builtin

    if not isinstance(scene, str) or not scene.strip():
        raise MvptError(
            f"must be a built-in scene name or a scene file, got {scene!r}", key="scene"
        )
    if scene in BUILTIN_SCENES:
        return
    if _is_scene_file(scene):
        if not Path(scene).is_file():
            raise MvptError(f"scene file {scene} does not exist", key="scene")
        return
    get_builtin(scene)  # raises the "unknown scene ... built-in scenes are ..." error


def parse_export(value: Any, key: str = "export") -> tuple[str, ...]:
    """``"nerf,quilt"`` or ``["nerf", "quilt"]`` -> ``("nerf", "quilt")``, each one of EXPORTS."""
    if isinstance(value, str):
        names = [v.strip() for v in value.split(",") if v.strip()]
    elif isinstance(value, list | tuple) and all(isinstance(v, str) for v in value):
        names = [v.strip() for v in value]
    else:
        raise MvptError(
            f'expected names from {", ".join(EXPORTS)} (e.g. "nerf,quilt"), got {value!r}',
            key=key,
        )
    for name in names:
        if name not in EXPORTS:
            close = difflib.get_close_matches(name, EXPORTS, n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise MvptError(f"unknown export {name!r}; {hint}use {', '.join(EXPORTS)}", key=key)
    return tuple(dict.fromkeys(names))


def parse_resolution(value: Any, key: str = "resolution") -> tuple[int, int]:
    """``"WxH"`` or ``[W, H]`` -> ``(W, H)``; both at least 1."""
    w = h = None
    if isinstance(value, str):
        m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", value)
        if m:
            w, h = int(m.group(1)), int(m.group(2))
    elif isinstance(value, list | tuple) and len(value) == 2:
        if all(isinstance(v, int) and not isinstance(v, bool) for v in value):
            w, h = value
    if w is None or h is None:
        raise MvptError(f"expected WxH (e.g. 256x256) or [W, H], got {value!r}", key=key)
    if w < 1 or h < 1:
        raise MvptError(f"film is empty ({w}x{h}); use e.g. 256x256", key=key)
    return (int(w), int(h))


def parse_target(value: Any, key: str = "target") -> tuple[float, float, float]:
    """``"X,Y,Z"`` or ``[x, y, z]`` -> ``(x, y, z)``, finite numbers."""
    parts = value.split(",") if isinstance(value, str) else value
    if isinstance(parts, list | tuple) and len(parts) == 3:
        try:
            point = tuple(float(p) for p in parts)
        except (TypeError, ValueError):
            point = None
        if point is not None and all(math.isfinite(c) for c in point):
            if not any(isinstance(p, bool) for p in parts):
                return point  # type: ignore[return-value]
    raise MvptError(f"expected X,Y,Z (three finite numbers, e.g. 0,0.5,0), got {value!r}", key=key)


# ---------------------------------------------------------------------------
# Job files
# ---------------------------------------------------------------------------

#: Top-level keys declared as Job options (scene, rig, resolution, pixel_filter, out, ...).
_JOB_OPTIONS = tuple(s.name for s in specs(Job) if s.option.toml)
ANIMATION_KEYS = ("animation", "deform", "camera_path")
TOP_KEYS = (*_JOB_OPTIONS, "params", "render", "observers", *ANIMATION_KEYS)
OBSERVER_KEYS = tuple(f.name for f in fields(Observer))


def _as_point2(value: Any, key: str, source: str | None) -> tuple[float, float]:
    if isinstance(value, list) and len(value) == 2:
        return (as_float(value[0], f"{key}[0]", source), as_float(value[1], f"{key}[1]", source))
    raise bad_type(value, "two numbers [x, y] (pixels from the top-left corner)", key, source)


_OBSERVER_TYPES = {
    "name": as_str,
    "origin": as_vec3,
    "target": as_vec3,
    "up": as_vec3,
    "fov": as_float,
    "width": as_int,
    "height": as_int,
    "aperture_radius": as_float,
    "focus_distance": as_float,
    "t0": as_float,
    "t1": as_float,
    "pixel_filter": as_str,
    "near_clip": as_float,
    "principal_point": _as_point2,
    "filter_stddev": as_float,
    "sample_border": as_bool,
}

_TOML_POSITION = re.compile(r"\s*\(at line (\d+), column (\d+)\)\s*$")
_TOML_END = re.compile(r"\s*\(at end of document\)\s*$")


def _read_toml(path: Path) -> dict:
    try:
        text = path.read_bytes()
    except FileNotFoundError:
        raise MvptError("job file not found", source=str(path)) from None
    except OSError as e:
        raise MvptError(f"cannot read job file: {e.strerror}", source=str(path)) from None
    try:
        return tomllib.loads(text.decode("utf-8"))
    except UnicodeDecodeError:
        raise MvptError("job file is not UTF-8 text", source=str(path)) from None
    except tomllib.TOMLDecodeError as e:
        message = str(e)
        m = _TOML_POSITION.search(message)
        if m:
            line, column = m.group(1), m.group(2)
            message = _TOML_POSITION.sub("", message)
            raise MvptError(f"{message} (column {column})", source=f"{path}:{line}") from None
        if _TOML_END.search(message):
            last = text.decode("utf-8").count("\n") + 1
            message = _TOML_END.sub("", message)
            raise MvptError(
                f"{message} (at the end of the file)", source=f"{path}:{last}"
            ) from None
        raise MvptError(message, source=str(path)) from None


def _resolve_path(value: str, folder: Path) -> str:
    p = Path(value).expanduser()
    return str(p if p.is_absolute() else folder / p)


def _parse_observer(table: Any, i: int, source: str) -> Observer:
    key = f"observers[{i}]"
    table = as_table(table, key, source)
    check_keys(table, OBSERVER_KEYS, f"{key}.", source)
    for required in ("origin", "target"):
        if required not in table:
            raise MvptError(
                "is missing (every observer needs origin and target)",
                key=f"{key}.{required}",
                source=source,
            )
    values = {name: _OBSERVER_TYPES[name](v, f"{key}.{name}", source) for name, v in table.items()}
    values.setdefault("name", f"view{i}")
    obs = Observer(**values)
    try:
        return obs.validate(key=key)
    except MvptError as e:
        raise rekey(e, "", source) from None


def _top_level(data: dict, folder: Path, source: str) -> dict[str, Any]:
    """The Job options given at the top level of a job file, paths resolved."""
    values: dict[str, Any] = {}
    for name in _JOB_OPTIONS:
        if name not in data:
            continue
        if name in ("resolution", "export", "target"):
            parse = {"resolution": parse_resolution, "export": parse_export}.get(name, parse_target)
            try:
                values[name] = parse(data[name])
            except MvptError as e:
                raise rekey(e, "", source) from None
            continue
        if name in ("export_split", "checkpoint_every"):
            values[name] = as_float(data[name], name, source)
            continue
        if name == "workers":
            values[name] = as_int(data[name], name, source)
            continue
        value = as_str(data[name], name, source)
        if name in ("out", "cameras", "envmap") or (
            name == "scene" and (_is_scene_file(value) or "/" in value or "\\" in value)
        ):
            value = _resolve_path(value, folder)
        values[name] = value
    return values


def _params(table: Any, source: str) -> dict[str, str]:
    """``[params]``: XML substitutions as strings (numbers and booleans converted)."""
    params = {}
    for name, value in as_table(table, "params", source).items():
        if isinstance(value, bool):
            value = "true" if value else "false"
        elif isinstance(value, int | float):
            value = str(value)
        params[name] = as_str(value, f"params.{name}", source)
    return params


def load_job(path: str | Path) -> Job:
    """Read a TOML job file into a validated :class:`Job`."""
    path = Path(path)
    source = str(path)
    data = _read_toml(path)
    folder = path.parent

    check_keys(data, TOP_KEYS, "", source)
    job = Job(**_top_level(data, folder, source))
    if "params" in data:
        job.params = _params(data["params"], source)
    if "render" in data:
        values = from_table(RenderSettings, data["render"], "render.", source)
        if "spp" in values and "time" in values:
            raise MvptError(
                "give either render.spp or render.time, not both", key="render.time", source=source
            )
        try:
            job.settings = RenderSettings(**values)
        except MvptError as e:
            raise rekey(e, "", source) from None
    if "observers" in data:
        tables = data["observers"]
        if not isinstance(tables, list):
            raise bad_type(tables, "an array of [[observers]] tables", "observers", source)
        job.observers = [_parse_observer(t, i, source) for i, t in enumerate(tables)]
    if any(k in data for k in ANIMATION_KEYS):
        job.animation = parse_animation(
            {k: data[k] for k in ANIMATION_KEYS if k in data}, source, folder
        )

    try:
        job.validate()
    except MvptError as e:
        if e.source is not None and e.source != source:
            raise  # about another file (the cameras file): its own name and line
        prefix = "render." if e.key in _RENDER_FIELDS else ""
        raise rekey(e, prefix, source) from None
    return job
