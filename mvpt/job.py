"""Jobs: a scene, its observers and the render settings.

A job can be built in code, read from a TOML job file (:func:`load_job`) or
from CLI flags; all three end up as one :class:`Job`.

A job file looks like this (every key but ``scene`` is optional)::

    scene = "cornell-box"          # a built-in scene, or "scenes/room.xml"
    rig = "grid:3x3:0.05"          # see mvpt.observers.RIG_SYNTAX
    resolution = [256, 256]        # or "256x256"
    out = "out/grid"               # output folder

    [params]                       # XML $name substitutions
    spp = "64"

    [render]
    method = "independent"         # or "multiview"
    spp = 64                       # or: time = 30.0 (seconds)
    max_depth = 8
    seed = 0
    sampler = "multijitter"
    backend = "llvm"               # or "cuda"
    control_variate = false        # weight-sum control variate (default: motion, adaptive)
    emitter_control_variate = true # where that is off: beta = Le inside lights
    film_strata = "shared"         # film points over all passes: shared, per-pixel, off
    vertex_strata = true           # first vertex's samples on that sequence too
    seen_emission = 0.03           # emission seen directly on its own (0: by the paths)

    [render.multiview]             # free-form options of the multi-view method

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
import re
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from .errors import MvptError
from .observers import Observer, parse_rig, validate_observers
from .scene.animation import Animation, parse_animation

METHODS = ("independent", "multiview")
#: MIS weights of the multi-view method (see mvpt.sharing.weights).
WEIGHT_MODES = ("unbiased", "paper", "selected")
SAMPLERS = ("independent", "stratified", "multijitter", "orthogonal", "ldsampler")
FILM_STRATA = ("shared", "per-pixel", "off")
BACKENDS = ("llvm", "cuda")


@dataclass(frozen=True)
class MultiviewSettings:
    """Study switches (job table ``[render.multiview]``)."""

    share: bool = True
    #: Off by default: with the unbiased weight a contribution is at most the
    #: native estimate f_k / D_k (the denominator holds D_k g_k), so the
    #: Jacobian roulette is not needed against fireflies; it only adds roulette
    #: noise and an O(M^2) denominator (docs/derivations.md, "Selection").
    jacobian_selection: bool = False
    #: Off by default too: the mixture bounce bounds each member's BSDF weight
    #: by n_sel f_k / pdf_k, and on cornell-glossy grid:3x3:0.05 sharing every
    #: glossy vertex won at equal time in all 5 paired runs (the O(M^2) roulette
    #: of glossy lanes costs spp; docs/derivations.md, "Selection").
    material_selection: bool = False
    share_emitters: bool = True
    #: More paths, traced by the independent method, in the pixels that see a
    #: surface the method does not share, or a glossy lobe with alpha below
    #: ``unshared_alpha`` (static renders; mvpt.integrators.unshared).
    unshared_paths: bool = True
    unshared_alpha: float = 0.05
    #: The shared vertex's bounce and light samples from one pattern per pass,
    #: the same in every pixel, the views on consecutive segments of one
    #: sequence (static renders, uniform passes; mvpt.integrators.view_patterns).
    #: Off by default: lower error per pixel, but correlated between pixels
    #: (8x8-block MSE 7x the independent method's on stereo at equal time).
    view_patterns: bool = False
    weights: str = "unbiased"
    #: Motion passes: observers equal but for their shutter (the frames of a
    #: still camera) are one technique at a time t: one path per pixel, splatted
    #: into each open one (mvpt.integrators.timing).  Off: each is traced and
    #: shared through the shift, visibility ray and MIS weight like any other.
    merge_coincident: bool = True
    #: Chunks shared among at most this many observers run as one kernel
    #: (mvpt.integrators.fused: each prefix's members one after another in
    #: straight-line code), larger ones in stages over pair lanes; 0: always
    #: in stages.  The same estimator either way.  (cornell-box, 256x256, cost
    #: per path against the independent method, fused / staged: stereo
    #: 1.01-1.10 / 1.25-1.42, grid:3x3 1.27-1.58 / 1.57-1.93, grid:5x5
    #: 2.21-2.41 / 2.77-4.15; grid:5x5 compiles in 6.5 s, once.)
    fused_max_members: int = 25

    @staticmethod
    def from_dict(options: dict) -> MultiviewSettings:
        known = MultiviewSettings.__dataclass_fields__
        for key in options:
            if key not in known:
                raise MvptError(
                    f"unknown option; known: {', '.join(known)}", key=f"render.multiview.{key}"
                )
        s = MultiviewSettings(**options)
        if not isinstance(s.unshared_alpha, int | float) or not s.unshared_alpha >= 0:
            raise MvptError(
                f"must be a number >= 0 (a GGX/Beckmann alpha), not {s.unshared_alpha!r}",
                key="render.multiview.unshared_alpha",
            )
        fmax = s.fused_max_members
        if isinstance(fmax, bool) or not isinstance(fmax, int) or fmax < 0:
            raise MvptError(
                f"must be a whole number >= 0 (0: never fused), not {fmax!r}",
                key="render.multiview.fused_max_members",
            )
        if s.weights not in WEIGHT_MODES:
            raise MvptError(
                f"unknown weights {s.weights!r}; use one of {', '.join(WEIGHT_MODES)}",
                key="render.multiview.weights",
            )
        return s


@dataclass
class RenderSettings:
    """How to render.  ``spp`` and ``time`` exclude each other (time wins if set)."""

    method: str = "independent"
    spp: int = 16
    time: float | None = None
    max_depth: int = 8
    rr_depth: int = 5
    seed: int = 0
    sampler: str = "multijitter"
    backend: str | None = None
    #: Largest number of samples in one wavefront (bounds memory).
    wavefront_size: int = 1 << 22
    quiet: bool = False
    #: Adaptive sampling (mvpt.adaptive): pilot passes, then a sample map.
    adaptive: bool = False
    #: Stop once the mean relative error estimate is below this (adaptive only).
    target_error: float | None = None
    #: The weight-sum control variate (mvpt.film.combine_halves): needs two
    #: independent half films (spp mode then splits multi-view and tent renders
    #: in two); unbiased; no effect where every pixel's weights sum to exactly
    #: its sample count (independent method, box filter, static scene).
    #: None (the default): on for adaptive and motion renders, whose halves are
    #: independent anyway; off for static ones, whose film points then follow
    #: one sequence over the whole render, which measured better (see
    #: Renderer.film_sequence).
    control_variate: bool | None = None
    #: Where that is off: the emitter control variate (mvpt.integrators.emitter_cv),
    #: a beta fixed by rays through the bins' corners inside lights seen directly.
    emitter_control_variate: bool = True
    #: Film points stratified over all the passes of a half film by a Sobol
    #: sequence (mvpt.integrators.wavefront.stratified_offsets) instead of by
    #: the sampler, which stratifies within one pass only: one pattern for all
    #: the pixels of an observer ("shared"), one per pixel ("per-pixel"), or
    #: the sampler's ("off").  See FILM_STRATA.
    film_strata: str = "shared"
    #: The first vertex's light, bounce and lobe samples (and the multi-view
    #: member choice) from the same points of the pixel's Sobol sequence as
    #: its film points, Owen-scrambled per pixel
    #: (mvpt.integrators.sobol), so that they are stratified over all the
    #: passes and jointly with the film point; uniform passes with
    #: film_strata on.  False: the sampler's, stratified within a pass.
    vertex_strata: bool = True
    #: The emission seen directly (a camera ray's first hit) estimated on its
    #: own with camera rays only (mvpt.integrators.seen_emission), in the
    #: pixels that a light's edge may cross: this share of a pass's time in
    #: time mode, of its path samples (as camera rays) in spp mode; 0: the
    #: paths estimate it.  Static, non-adaptive renders only (elsewhere the
    #: paths do it).
    seen_emission: float = 0.03
    #: Multi-view options (issue 3): see mvpt.integrators.multiview.
    multiview: dict = field(default_factory=dict)

    def validate(self) -> RenderSettings:
        if not isinstance(self.multiview, dict):
            raise MvptError("must be a table of options", key="render.multiview")
        MultiviewSettings.from_dict(self.multiview)
        if self.method not in METHODS:
            raise MvptError(
                f"unknown method {self.method!r}; use one of {', '.join(METHODS)}", key="method"
            )
        if self.sampler not in SAMPLERS:
            raise MvptError(
                f"unknown sampler {self.sampler!r}; use one of {', '.join(SAMPLERS)}", key="sampler"
            )
        if self.film_strata not in FILM_STRATA:
            raise MvptError(
                f"unknown film strata {self.film_strata!r}; use one of {', '.join(FILM_STRATA)}",
                key="film_strata",
            )
        if not isinstance(self.vertex_strata, bool):
            raise MvptError(
                f"must be true or false, got {self.vertex_strata!r}", key="vertex_strata"
            )
        if not (isinstance(self.seen_emission, (int, float)) and self.seen_emission >= 0):
            raise MvptError(
                f"must be a share >= 0 (of the render's time), got {self.seen_emission!r}",
                key="seen_emission",
            )
        if self.time is None and not (isinstance(self.spp, int) and self.spp >= 1):
            raise MvptError(f"must be a whole number >= 1, got {self.spp!r}", key="spp")
        if self.time is not None and not self.time > 0:
            raise MvptError(f"must be > 0 seconds, got {self.time!r}", key="time")
        if not (isinstance(self.max_depth, int) and self.max_depth >= 1):
            raise MvptError(f"must be a whole number >= 1, got {self.max_depth!r}", key="max_depth")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise MvptError(f"must be a whole number >= 0, got {self.seed!r}", key="seed")
        if self.target_error is not None:
            if not self.adaptive:
                raise MvptError("needs adaptive sampling (--adaptive)", key="target_error")
            if not self.target_error > 0:
                raise MvptError(f"must be > 0, got {self.target_error!r}", key="target_error")
        if self.wavefront_size < 1024:
            raise MvptError(f"must be >= 1024, got {self.wavefront_size}", key="wavefront_size")
        return self


_SETTINGS_FIELDS = tuple(f.name for f in fields(RenderSettings))

#: A camera used only to check that a rig spec parses (the real base is the scene's).
_PROBE_CAMERA = Observer(name="cam", origin=(0.0, 0.0, 1.0), target=(0.0, 0.0, 0.0))


@dataclass
class Job:
    """Everything needed to render: scene, observers (rig or explicit), settings.

    ``scene`` is a built-in scene name or a path to a Mitsuba XML file;
    ``params`` are XML ``$name`` substitutions (like ``mitsuba -D name=value``).
    Observers come from ``observers`` if given, else from ``rig`` applied to the
    scene's camera (or to each of the XML file's sensors' first one), else from
    the scene's own sensors.  ``resolution`` overrides every observer's film.
    """

    scene: str = "cornell-box"
    params: dict[str, str] = field(default_factory=dict)
    rig: str | None = None
    observers: list[Observer] | None = None
    resolution: tuple[int, int] | None = None
    #: Pixel filter of every observer ("box" or "tent"), overriding theirs.
    pixel_filter: str | None = None
    settings: RenderSettings = field(default_factory=RenderSettings)
    out: str | None = None
    #: Keyframed motion from the job file (``[[animation]]``, ``[[deform]]``,
    #: ``[[camera_path]]``); None: the scene's own (built-ins) or static.
    animation: Animation | None = None

    def with_overrides(self, **overrides: Any) -> Job:
        """A copy with every given non-None value replaced.

        Keys are Job fields (``scene``, ``rig``, ``resolution``, ``out``,
        ``params``, ``observers``, ``settings``) or RenderSettings fields
        (``spp``, ``time``, ``method``, ``seed``, ...).  ``params`` are merged
        into the job's own (like ``-D`` on top of a job file); ``resolution``
        may be ``"WxH"``; a ``rig`` drops the job's explicit observers and an
        ``spp`` drops its time budget, so the override is what takes effect.
        """
        job_fields = {f.name for f in fields(Job)}
        unknown = [k for k in overrides if k not in job_fields and k not in _SETTINGS_FIELDS]
        if unknown:
            raise TypeError(f"Job.with_overrides() got unknown keys: {', '.join(unknown)}")
        given = {k: v for k, v in overrides.items() if v is not None}

        settings = given.pop("settings", self.settings)
        settings_changes = {k: given.pop(k) for k in list(given) if k in _SETTINGS_FIELDS}
        if "spp" in settings_changes and "time" not in settings_changes:
            settings_changes["time"] = None
        settings = replace(settings, multiview=dict(settings.multiview), **settings_changes)

        changes: dict[str, Any] = {"settings": settings, "params": dict(self.params)}
        if "params" in given:
            changes["params"].update({str(k): str(v) for k, v in given.pop("params").items()})
        if "resolution" in given:
            given["resolution"] = parse_resolution(given["resolution"])
        if "rig" in given and "observers" not in given:
            changes["observers"] = None
        elif self.observers is not None:
            changes["observers"] = list(self.observers)
        changes.update(given)
        return replace(self, **changes)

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
        if self.rig is not None:
            if not isinstance(self.rig, str):
                raise MvptError(f"must be a rig spec string, got {self.rig!r}", key="rig")
            parse_rig(self.rig, _PROBE_CAMERA)
        if self.observers is not None:
            if not self.observers:
                raise MvptError(
                    "is empty: give at least one [[observers]] table, or a rig instead",
                    key="observers",
                )
            observers = self.observers
            if self.resolution is not None:
                w, h = parse_resolution(self.resolution)
                observers = [replace(o, width=w, height=h) for o in observers]
            validate_observers(observers)
        if self.out is not None and not (isinstance(self.out, str) and self.out.strip()):
            raise MvptError(f"must be a folder path, got {self.out!r}", key="out")
        backend = self.settings.backend
        if backend is not None and backend not in BACKENDS:
            raise MvptError(
                f"unknown backend {backend!r}; use one of: {', '.join(BACKENDS)}", key="backend"
            )
        self.settings.validate()
        return self

    @property
    def scene_stem(self) -> str:
        """The scene's short name: the built-in name or the XML file's stem."""
        return Path(self.scene).stem if self.scene.endswith(".xml") else self.scene


def _check_scene(scene: Any) -> None:
    from .scene.builtin import BUILTIN_SCENES, get_builtin

    if not isinstance(scene, str) or not scene.strip():
        raise MvptError(
            f"must be a built-in scene name or an .xml file, got {scene!r}", key="scene"
        )
    if scene in BUILTIN_SCENES:
        return
    if scene.lower().endswith(".xml"):
        if not Path(scene).is_file():
            raise MvptError(f"scene file {scene} does not exist", key="scene")
        return
    get_builtin(scene)  # raises the "unknown scene ... built-in scenes are ..." error


# ---------------------------------------------------------------------------
# Parsing helpers
# ---------------------------------------------------------------------------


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


def _type_name(value: Any) -> str:
    return {
        bool: "a boolean",
        int: "an integer",
        float: "a number",
        str: "a string",
        list: "an array",
        dict: "a table",
    }.get(type(value), type(value).__name__)


def _bad_type(value: Any, expected: str, key: str, source: str | None) -> MvptError:
    return MvptError(
        f"must be {expected}, got {value!r} ({_type_name(value)})", key=key, source=source
    )


def _as_int(value: Any, key: str, source: str | None) -> int:
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    raise _bad_type(value, "a whole number", key, source)


def _as_float(value: Any, key: str, source: str | None) -> float:
    if isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value):
        return float(value)
    raise _bad_type(value, "a finite number", key, source)


def _as_str(value: Any, key: str, source: str | None) -> str:
    if isinstance(value, str):
        return value
    raise _bad_type(value, "a string", key, source)


def _as_bool(value: Any, key: str, source: str | None) -> bool:
    if isinstance(value, bool):
        return value
    raise _bad_type(value, "true or false", key, source)


def _as_vec3(value: Any, key: str, source: str | None) -> tuple[float, float, float]:
    if isinstance(value, list) and len(value) == 3:
        return tuple(_as_float(v, f"{key}[{i}]", source) for i, v in enumerate(value))  # type: ignore[return-value]
    raise _bad_type(value, "three numbers [x, y, z]", key, source)


def _as_table(value: Any, key: str, source: str | None) -> dict:
    if isinstance(value, dict):
        return value
    raise _bad_type(value, "a table", key, source)


def _check_keys(table: dict, known: tuple[str, ...], prefix: str, source: str | None) -> None:
    for name in table:
        if name not in known:
            key = f"{prefix}{name}"
            close = difflib.get_close_matches(name, known, n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            where = f"[{prefix.rstrip('.')}]" if prefix else "the top level"
            raise MvptError(
                f"unknown key; {hint}known keys in {where}: {', '.join(known)}",
                key=key,
                source=source,
            )


def _rekey(err: MvptError, key_prefix: str, source: str | None) -> MvptError:
    """The same error with ``key_prefix`` in front of its key and ``source`` set."""
    message = str(err)
    if err.source and message.startswith(f"{err.source}: "):
        message = message[len(err.source) + 2 :]
    if err.key and message.startswith(f"{err.key}: "):
        message = message[len(err.key) + 2 :]
    key = f"{key_prefix}{err.key}" if err.key else key_prefix.rstrip(".") or None
    return MvptError(message, key=key, source=source)


# ---------------------------------------------------------------------------
# Job files
# ---------------------------------------------------------------------------

TOP_KEYS = (
    "scene",
    "rig",
    "resolution",
    "pixel_filter",
    "out",
    "params",
    "render",
    "observers",
    "animation",
    "deform",
    "camera_path",
)
ANIMATION_KEYS = ("animation", "deform", "camera_path")
RENDER_KEYS = (
    "method",
    "spp",
    "time",
    "max_depth",
    "rr_depth",
    "seed",
    "sampler",
    "backend",
    "wavefront_size",
    "adaptive",
    "target_error",
    "control_variate",
    "emitter_control_variate",
    "film_strata",
    "vertex_strata",
    "seen_emission",
    "multiview",
)
OBSERVER_KEYS = tuple(f.name for f in fields(Observer))

_RENDER_TYPES = {
    "method": _as_str,
    "spp": _as_int,
    "time": _as_float,
    "max_depth": _as_int,
    "rr_depth": _as_int,
    "seed": _as_int,
    "sampler": _as_str,
    "backend": _as_str,
    "wavefront_size": _as_int,
    "adaptive": _as_bool,
    "target_error": _as_float,
    "control_variate": _as_bool,
    "emitter_control_variate": _as_bool,
    "film_strata": _as_str,
    "vertex_strata": _as_bool,
    "seen_emission": _as_float,
    "multiview": _as_table,
}

_OBSERVER_TYPES = {
    "name": _as_str,
    "origin": _as_vec3,
    "target": _as_vec3,
    "up": _as_vec3,
    "fov": _as_float,
    "width": _as_int,
    "height": _as_int,
    "aperture_radius": _as_float,
    "focus_distance": _as_float,
    "t0": _as_float,
    "t1": _as_float,
    "pixel_filter": _as_str,
    "near_clip": _as_float,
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
    table = _as_table(table, key, source)
    _check_keys(table, OBSERVER_KEYS, f"{key}.", source)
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
        raise _rekey(e, "", source) from None


def load_job(path: str | Path) -> Job:
    """Read a TOML job file into a validated :class:`Job`."""
    path = Path(path)
    source = str(path)
    data = _read_toml(path)
    folder = path.parent

    _check_keys(data, TOP_KEYS, "", source)
    job = Job()

    if "scene" in data:
        scene = _as_str(data["scene"], "scene", source)
        if scene.lower().endswith(".xml") or "/" in scene or "\\" in scene:
            scene = _resolve_path(scene, folder)
        job.scene = scene
    if "rig" in data:
        job.rig = _as_str(data["rig"], "rig", source)
    if "resolution" in data:
        try:
            job.resolution = parse_resolution(data["resolution"])
        except MvptError as e:
            raise _rekey(e, "", source) from None
    if "pixel_filter" in data:
        job.pixel_filter = _as_str(data["pixel_filter"], "pixel_filter", source)
    if "out" in data:
        job.out = _resolve_path(_as_str(data["out"], "out", source), folder)

    if "params" in data:
        params = _as_table(data["params"], "params", source)
        for name, value in params.items():
            if isinstance(value, bool):
                value = "true" if value else "false"
            elif isinstance(value, int | float):
                value = str(value)
            job.params[name] = _as_str(value, f"params.{name}", source)

    if "render" in data:
        render = _as_table(data["render"], "render", source)
        _check_keys(render, RENDER_KEYS, "render.", source)
        values = {
            name: _RENDER_TYPES[name](v, f"render.{name}", source) for name, v in render.items()
        }
        if "spp" in values and "time" in values:
            raise MvptError(
                "give either render.spp or render.time, not both", key="render.time", source=source
            )
        job.settings = RenderSettings(**values)

    if "observers" in data:
        tables = data["observers"]
        if not isinstance(tables, list):
            raise _bad_type(tables, "an array of [[observers]] tables", "observers", source)
        job.observers = [_parse_observer(t, i, source) for i, t in enumerate(tables)]

    if any(k in data for k in ANIMATION_KEYS):
        job.animation = parse_animation(
            {k: data[k] for k in ANIMATION_KEYS if k in data}, source, folder
        )

    try:
        job.validate()
    except MvptError as e:
        prefix = "render." if e.key in _SETTINGS_FIELDS else ""
        raise _rekey(e, prefix, source) from None
    return job
