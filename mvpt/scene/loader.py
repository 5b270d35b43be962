"""Loading a scene: a built-in name, a Mitsuba 3 XML file, a glTF 2.0 file or a USD stage.

:func:`load_scene` returns a :class:`LoadedScene`: the
Mitsuba scene, the cameras it defines (as :class:`~mvpt.observers.Observer`),
and where it came from; scene files go by their suffix (:data:`SCENE_FORMATS`),
glTF to :mod:`mvpt.scene.gltf`, USD to :mod:`mvpt.scene.usd` (both return an
:class:`~mvpt.scene.importing.ImportedScene`).  XML parameters are passed like ``mitsuba -D
name=value``; relative paths inside the file (meshes, textures) resolve from
the file's folder (Mitsuba's ``load_file`` puts that folder on its file
resolver while it loads).

Mitsuba reports problems as ``RuntimeError("[parser.cpp:1718] At FILE (line L,
col C): ...")``; :func:`_xml_error` turns them into one-line :class:`MvptError`
messages of the form ``FILE:LINE: reason``.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import MvptError
from ..observers import Observer
from .animation import Animation
from .builtin import BUILTIN_SCENES, get_builtin

if TYPE_CHECKING:  # pragma: no cover
    import mitsuba as mi

    from .importing import ImportedScene
    from .target import Target

#: Mitsuba class names of the sensors mvpt can turn into observers.
SUPPORTED_SENSORS = {"PerspectiveCamera": "perspective", "ThinLensCamera": "thinlens"}

#: Scene files by suffix: what reads them.
SCENE_FORMATS = {
    ".xml": "Mitsuba XML",
    ".gltf": "glTF 2.0",
    ".glb": "glTF 2.0 (binary)",
    ".usd": "USD",
    ".usda": "USD (text)",
    ".usdc": "USD (binary)",
    ".usdz": "USD (package)",
}

#: Keyword arguments of ``mi.load_file`` itself; they cannot be XML parameters.
_RESERVED_PARAMS = ("path", "parallel", "optimize")


@dataclass(frozen=True)
class ImportOptions:
    """What a scene importer (glTF, USD) takes beyond the file."""

    animation: str | None = None  # a named animation of the file (None: the first)
    envmap: str | None = None  # an environment map (EXR/HDR) for files without one


@dataclass
class LoadedScene:
    """A loaded scene and the cameras it defines."""

    name: str  # built-in name or file stem
    source: str  # "builtin:NAME" or the absolute XML path
    scene: mi.Scene
    cameras: list[Observer]  # the built-in's camera, or one per XML <sensor>
    scene_dict: dict | None = None  # built-ins: the dict the scene was built from
    animation: Animation | None = None  # built-ins: their animation (XML scenes: None)
    #: Whether the cameras' targets are points they look at (built-ins); an XML
    #: sensor's to_world gives a direction only (target: one unit ahead), and rigs
    #: find the point in the scene (mvpt.scene.target).
    aimed: bool = False
    #: The point the job's rig turns about, where it has one (mvpt.api.rig_target).
    rig_target: Target | None = None
    #: What could not be mapped and the fallback used, one line each (said once on load).
    fallbacks: list[str] = field(default_factory=list)
    #: The file's named animations (glTF); the one used is ``ImportOptions.animation``.
    animations: tuple[str, ...] = ()
    #: Imported files: the time range of the animation used (a frames rig without
    #: FPS spans it, mvpt.observers.rig_frames); None: no animation.
    time_range: tuple[float, float] | None = None
    #: Imported files: the lights that are not surfaces, one line each
    #: ("point 'Lamp' at (x, y, z), 1.2 W/sr"), for summaries (mvpt inspect).
    lights: list[str] = field(default_factory=list)
    #: Imported files: each material and what it became ("Wood: principled, normal map").
    materials: list[str] = field(default_factory=list)


def load_scene(
    spec: str, params: dict[str, str] | None = None, options: ImportOptions | None = None
) -> LoadedScene:
    """Load a built-in scene by name, or a scene file by path (:data:`SCENE_FORMATS`).

    ``params`` replace ``<default>`` values / ``$name`` references in an XML file
    (values are strings, as with ``mitsuba -D name=value``); built-ins take none.
    ``options`` (an environment map, a named animation) go to the importers of
    glTF files and USD stages (the environment map); built-ins and XML files take none.
    """
    import mitsuba as mi

    options = options or ImportOptions()
    if spec in BUILTIN_SCENES:
        if params:
            raise MvptError(f"built-in scene {spec!r} takes no parameters", key="params")
        _no_import_options(options, f"built-in scene {spec!r}")
        builtin = get_builtin(spec)
        scene_dict = builtin.build()
        animation = builtin.animation() if builtin.animation else None
        return LoadedScene(
            spec,
            f"builtin:{spec}",
            mi.load_dict(scene_dict),
            [builtin.camera],
            scene_dict,
            animation,
            aimed=True,
        )

    path = Path(spec).expanduser()
    suffix = path.suffix.lower()
    if suffix not in SCENE_FORMATS and not path.exists() and os.sep not in spec:
        get_builtin(spec)  # raises: unknown built-in, mentioning scene files
    path = path.resolve()
    if not path.is_file():
        raise MvptError(f"no such file: {path}", key="scene")
    if suffix not in SCENE_FORMATS:
        raise MvptError(
            f"{path} is not a scene file mvpt reads (give {', '.join(SCENE_FORMATS)} "
            "or a built-in name)",
            key="scene",
        )
    kind = SCENE_FORMATS[suffix]
    if kind.startswith(("glTF", "USD")):
        what = "a glTF file" if kind.startswith("glTF") else "a USD stage"
        if params:
            raise MvptError(
                f"{what} takes no -D parameters (they are for Mitsuba XML files)",
                key="params",
                source=str(path),
            )
        if kind.startswith("glTF"):
            from .gltf import load_gltf

            return _imported(path, load_gltf(path, options.animation, options.envmap))
        from .usd import load_usd

        if options.animation is not None:
            raise MvptError(
                f"{what} has no named animations (--animation is for glTF files)",
                key="animation_name",
            )
        return _imported(path, load_usd(path, envmap=options.envmap))
    _no_import_options(options, "a Mitsuba XML file")
    return _load_xml(path, params)


def _imported(path: Path, s: ImportedScene) -> LoadedScene:
    """What an importer (glTF, USD) made of the file at ``path``, as a LoadedScene
    (ImportedScene's fields are LoadedScene's of the same names)."""
    return LoadedScene(path.stem, str(path), **{f.name: getattr(s, f.name) for f in fields(s)})


def _no_import_options(options: ImportOptions, what: str) -> None:
    """Import options are for glTF files and USD stages: say so where they would be ignored."""
    if options.envmap is not None:
        raise MvptError(
            f"{what} takes no environment map (--envmap is for glTF files and USD stages; "
            "add an envmap emitter to the XML scene instead)",
            key="envmap",
        )
    if options.animation is not None:
        raise MvptError(
            f"{what} has no named animations (--animation is for glTF files)",
            key="animation_name",
        )


def _load_xml(path: Path, params: dict[str, str] | None) -> LoadedScene:
    """A Mitsuba XML file, its sensors as cameras."""
    import mitsuba as mi

    params = {str(k): str(v) for k, v in (params or {}).items()}
    for k in params:
        if k in _RESERVED_PARAMS:
            raise MvptError(
                f"parameter name {k!r} is reserved by Mitsuba's loader; rename it", key="params"
            )
    try:
        scene = mi.load_file(str(path), **params)
        if len({s.ptr for s in scene.sensors()}) < len(scene.sensors()):
            # Mitsuba's optimize pass merges identical sensors (ids and all); keep them apart.
            scene = mi.load_file(str(path), optimize=False, **params)
    except RuntimeError as exc:
        raise _xml_error(path, exc) from None

    cameras: list[Observer] = []
    for i, sensor in enumerate(scene.sensors()):
        name = _sensor_name(sensor.id(), i)
        while any(c.name == name for c in cameras):
            name += f"-{i}"
        cameras.append(observer_from_sensor(sensor, name, source=str(path)))
    return LoadedScene(path.stem, str(path), scene, cameras, None)


def observer_from_sensor(sensor: mi.Sensor, name: str, source: str | None = None) -> Observer:
    """The :class:`Observer` that reproduces a Mitsuba perspective or thinlens sensor."""
    import drjit as dr
    import mitsuba as mi

    kind = SUPPORTED_SENSORS.get(sensor.class_name())
    if kind is None:
        raise MvptError(
            f"sensor {name!r} (Mitsuba {sensor.class_name()}) is not supported; "
            "use a perspective or thinlens sensor",
            source=source,
        )
    p = mi.traverse(sensor)

    def scalar(key: str, default: float = 0.0) -> float:
        return _f32(dr.ravel(p[key])[0]) if key in p else default

    film = sensor.film()
    size, crop = tuple(film.size()), tuple(film.crop_size())
    if size != crop:
        raise MvptError(
            f"sensor {name!r}: film crop windows are not supported (crop {crop} of {size})",
            source=source,
        )

    m = np.array(sensor.world_transform().matrix, dtype=np.float64).reshape(4, 4)
    if np.linalg.det(m[:3, :3]) < 0:
        raise MvptError(
            f"sensor {name!r}: to_world mirrors the image (negative scale); remove it",
            source=source,
        )
    origin = m[:3, 3]
    forward = m[:3, 2] / np.linalg.norm(m[:3, 2])
    up = m[:3, 1] / np.linalg.norm(m[:3, 1])
    t0 = _f32(sensor.shutter_open())
    # Mitsuba's offsets are fractions of the film added to the film sample: the
    # optical axis meets the film at (1/2 - offset) of its size.
    offset = (scalar("principal_point_offset_x"), scalar("principal_point_offset_y"))
    principal_point = None
    if offset != (0.0, 0.0):
        principal_point = ((0.5 - offset[0]) * size[0], (0.5 - offset[1]) * size[1])
    return Observer(
        name=name,
        origin=_vec(origin),
        target=_vec(origin + forward),
        up=_vec(up),
        fov=scalar("x_fov"),
        width=int(size[0]),
        height=int(size[1]),
        aperture_radius=scalar("aperture_radius") if kind == "thinlens" else 0.0,
        focus_distance=scalar("focus_distance", 1.0) if kind == "thinlens" else 1.0,
        t0=t0,
        t1=_f32(t0 + sensor.shutter_open_time()),
        near_clip=_f32(sensor.near_clip()),
        principal_point=principal_point,
    )


def _f32(x) -> float:
    """A single-precision value as the shortest float that rounds to it (0.1, not 0.10000000149)."""
    return float(str(np.float32(x)))


def _vec(a) -> tuple[float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]))


def _sensor_name(sensor_id: str, index: int) -> str:
    """The sensor's id made into an observer name, or ``sensorN`` when it has none."""
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", sensor_id or "").strip("_")
    return name or f"sensor{index}"


# ---------------------------------------------------------------------------
# Mitsuba's error messages -> one line
# ---------------------------------------------------------------------------

_NOISE = re.compile(r"\[[A-Za-z_][\w.]*(?::\d+)?\]\s*")  # "[parser.cpp:1718] ", "[PLYMesh] "
_AT = re.compile(
    r'(?:At|Error while loading) "?(?P<file>[^"(]+?)"? '
    r"\(line (?P<line>\d+), col (?P<col>\d+)\):\s*(?P<why>.*)"
)
_PARSE = re.compile(
    r'Parsing of XML file "(?P<file>[^"]+)" failed: '
    r"(?P<why>.*?)\s*\(line (?P<line>\d+), col (?P<col>\d+)\)"
)
_UNSET = re.compile(r"undefined parameter: \$(?P<name>\w+)")
_PLUGIN = re.compile(r'failed to instantiate (?P<kind>\w+) plugin of type "(?P<type>[^"]+)"')
_MISSING = re.compile(
    r'(?:^|[\s:])"(?P<file>[^"]+)"[^"]*?(?:file not found|No such file or directory|does not exist)'
)


def _xml_error(path: Path, exc: Exception) -> MvptError:
    """One-line MvptError ``FILE:LINE: reason`` for an exception from ``mi.load_file``."""
    text = " ".join(str(exc).split())
    if m := _PARSE.search(text):
        src = f"{m['file']}:{m['line']}"
        return MvptError(
            f"XML parse error: {_NOISE.sub('', m['why'])} (column {m['col']})", source=src
        )
    m = _AT.search(text)
    src = f"{m['file']}:{m['line']}" if m else str(path)
    why = _NOISE.sub("", m["why"] if m else text)
    if u := _UNSET.search(why):
        n = u["name"]
        return MvptError(
            f"parameter ${n} is not set; pass it with -D {n}=VALUE "
            f'(or add <default name="{n}" value="..."/>)',
            source=src,
        )
    if missing := _MISSING.search(why):
        folder = Path(m["file"]).parent if m else path.parent
        wanted = _filename_in_xml(Path(m["file"]) if m else path, missing["file"])
        plugin = _PLUGIN.search(why)
        what = f"{plugin['kind']} {plugin['type']!r}" if plugin else "the scene"
        return MvptError(
            f"{what} needs file {wanted!r}, which does not exist (looked for {folder / wanted}; "
            "relative paths resolve from the XML file's folder)",
            source=src,
        )
    return MvptError(why, source=src)


def _filename_in_xml(xml: Path, reported: str) -> str:
    """The filename value written in ``xml`` that Mitsuba reported as ``reported``.

    Mitsuba's mesh loaders name only the base name; the XML has the path the
    user wrote, which is what they need to fix.
    """
    try:
        tags = re.findall(r"<string\b[^>]*>", xml.read_text(errors="replace"))
    except OSError:
        return reported
    values = [
        v[0] for t in tags if 'name="filename"' in t and (v := re.findall(r'value="([^"]+)"', t))
    ]
    for v in values:
        if v == reported or os.path.basename(v) == os.path.basename(reported):
            return v
    return reported
