"""Loading a scene: a built-in name, a Mitsuba 3 XML file, a glTF 2.0 file or a USD stage.

:func:`load_scene` returns a :class:`LoadedScene`: the
Mitsuba scene, the cameras it defines (as :class:`~mvpt.observers.Observer`),
and where it came from; scene files go by their suffix (:data:`SCENE_FORMATS`),
glTF to :mod:`mvpt.scene.gltf`, USD to :mod:`mvpt.scene.usd` (both return an
:class:`~mvpt.scene.importing.ImportedScene`).  XML parameters are passed like ``mitsuba -D
name=value``; relative paths inside the file (meshes, textures) resolve from
the file's folder (Mitsuba's ``load_file`` puts that folder on its file
resolver while it loads).  An XML sensor's film gives its observer's pixel filter
(:func:`film_filter`), ``sample_border`` and crop window; what mvpt does not
take from an XML file is listed once in ``LoadedScene.fallbacks``
(:func:`sensor_fallbacks`, :func:`scene_fallbacks`).

Mitsuba reports problems as ``RuntimeError("[parser.cpp:1718] At FILE (line L,
col C): ...")``; :func:`_xml_error` turns them into one-line :class:`MvptError`
messages of the form ``FILE:LINE: reason``.
"""

from __future__ import annotations

import math
import os
import re
from contextlib import contextmanager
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
    with _threads_for_loading():
        return _load_scene(spec, params, options)


@contextmanager
def _threads_for_loading():
    """At least 2 Dr.Jit threads while Mitsuba loads: with 1, its OpenEXR reader
    waits forever for a thread pool task (an EXR texture or environment map at
    ``--threads 1``, or in a 1-thread worker); the count is put back after."""
    import drjit as dr

    threads = dr.thread_count()
    if threads >= 2:
        yield
        return
    dr.set_thread_count(2)
    try:
        yield
    finally:
        dr.set_thread_count(threads)


def _load_scene(
    spec: str, params: dict[str, str] | None, options: ImportOptions | None
) -> LoadedScene:
    """:func:`load_scene` itself."""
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
    fallbacks: list[str] = []
    some = any(s.class_name() in SUPPORTED_SENSORS for s in scene.sensors())
    for i, sensor in enumerate(scene.sensors()):
        name = _sensor_name(sensor.id(), i)
        while any(c.name == name for c in cameras):
            name += f"-{i}"
        if sensor.class_name() not in SUPPORTED_SENSORS and some:  # (none: an error)
            fallbacks.append(f"sensor {name!r} (Mitsuba {sensor.class_name()}) is not used: "
                             "mvpt renders perspective and thinlens sensors")  # fmt: skip
            continue
        cameras.append(observer_from_sensor(sensor, name, source=str(path)))
        fallbacks += sensor_fallbacks(sensor, name)
    fallbacks += scene_fallbacks(scene)
    return LoadedScene(path.stem, str(path), scene, cameras, None, fallbacks=fallbacks)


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
    size, crop = tuple(film.size()), tuple(int(c) for c in film.crop_size())
    corner = tuple(int(c) for c in film.crop_offset())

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
    fov = scalar("x_fov")
    if crop != size:
        # A crop window: the film's pixels inside it, an off-axis view of the
        # window's size (the same pixel pitch) whose axis keeps its place.
        axis = principal_point or (0.5 * size[0], 0.5 * size[1])
        principal_point = (axis[0] - corner[0], axis[1] - corner[1])
        if principal_point == (0.5 * crop[0], 0.5 * crop[1]):
            principal_point = None
        tan_x = math.tan(math.radians(fov) / 2) * crop[0] / size[0]
        fov = _f32(math.degrees(2 * math.atan(tan_x)))
    pixel_filter, stddev = film_filter(film)
    return Observer(
        name=name,
        origin=_vec(origin),
        target=_vec(origin + forward),
        up=_vec(up),
        fov=fov,
        width=int(crop[0]),
        height=int(crop[1]),
        aperture_radius=scalar("aperture_radius") if kind == "thinlens" else 0.0,
        focus_distance=scalar("focus_distance", 1.0) if kind == "thinlens" else 1.0,
        t0=t0,
        t1=_f32(t0 + sensor.shutter_open_time()),
        near_clip=_f32(sensor.near_clip()),
        principal_point=principal_point,
        pixel_filter=pixel_filter,
        filter_stddev=stddev,
        sample_border=bool(film.sample_border()),
    )


#: Mitsuba's reconstruction filters that mvpt has (mvpt.filters).
FILTERS = {"BoxFilter": "box", "TentFilter": "tent", "GaussianFilter": "gaussian"}
#: What the others become: the tent, nearest to each in L2 of the normalised
#: profiles (Mitchell-Netravali 0.06, Catmull-Rom 0.12, Lanczos 0.20; the
#: gaussian's distances 0.10, 0.20, 0.26).
NEAREST_FILTER = "tent"
#: Film settings mvpt writes its own way, with their Mitsuba defaults (and
#: the values that change nothing): pixel formats, component formats, files.
FILM_SETTINGS = {
    "pixel_format": ("rgb",),
    "component_format": ("float16", "float32"),
    "file_format": ("OpenEXR",),
}


def film_filter(film: mi.Film) -> tuple[str, float]:
    """(pixel filter, gaussian stddev) of a Mitsuba film's reconstruction filter;
    one mvpt does not have gives :data:`NEAREST_FILTER` (:func:`sensor_fallbacks` says so)."""
    from ..observers import GAUSSIAN_STDDEV, MAX_GAUSSIAN_STDDEV

    rfilter = film.rfilter()
    name = FILTERS.get(rfilter.class_name(), NEAREST_FILTER)
    if name != "gaussian":
        return name, GAUSSIAN_STDDEV
    return name, min(_f32(rfilter.radius() / 4.0), MAX_GAUSSIAN_STDDEV)  # radius: 4 stddev


def _film_fields(film: mi.Film) -> dict[str, str]:
    """The ``name = value`` lines of a film's description (what Mitsuba exposes of
    its formats: traverse() has the sizes only)."""
    return dict(re.findall(r"^\s*(\w+) = ([^,\n]+),?$", str(film), re.MULTILINE))


def sensor_fallbacks(sensor: mi.Sensor, name: str) -> list[str]:
    """What mvpt does not take from a sensor it renders, and what it does instead,
    one line each: a filter it lacks, film formats, far clip, the sampler."""
    from ..observers import MAX_GAUSSIAN_STDDEV

    film = sensor.film()
    out = []
    rfilter = film.rfilter()
    kind = rfilter.class_name()
    if kind not in FILTERS:
        out.append(
            f"sensor {name!r}: film filter {kind.removesuffix('Filter')} is not available; "
            f"using {NEAREST_FILTER} (the nearest of box, tent, gaussian)"
        )
    elif kind == "GaussianFilter" and rfilter.radius() / 4.0 > MAX_GAUSSIAN_STDDEV * (1 + 1e-6):
        out.append(
            f"sensor {name!r}: gaussian filter stddev {rfilter.radius() / 4.0:g} is wider than "
            f"mvpt takes; using stddev {MAX_GAUSSIAN_STDDEV:g}"
        )
    fields = _film_fields(film)
    unused = [
        f"{key} {fields[key]}"
        for key, ok in FILM_SETTINGS.items()
        if key in fields and fields[key] not in ok
    ]
    if film.class_name() != "HDRFilm":
        unused.insert(0, f"film type {film.class_name()}")
    if unused:
        out.append(
            f"sensor {name!r}: {', '.join(unused)} not used: mvpt writes linear RGB "
            "(float32 OpenEXR, PNG previews; --rgba for alpha)"
        )
    if abs(sensor.far_clip() - 1e4) > 1e-3:
        out.append(f"sensor {name!r}: far_clip {sensor.far_clip():g} not used (no far clip)")
    sampler = sensor.sampler()
    if sampler.class_name() != "IndependentSampler" or sampler.sample_count() != 4:
        kind = sampler.class_name().removesuffix("Sampler").lower()
        out.append(
            f"sensor {name!r}: sampler {kind} ({sampler.sample_count()} spp) not used: "
            "--spp or --time set the samples, --sampler the sampler"
        )
    if sensor.get_medium() is not None:
        out.append(
            f"sensor {name!r}: medium {_object_name(sensor.get_medium())} not rendered "
            "(mvpt has no participating media): as in vacuum"
        )
    return out


def scene_fallbacks(scene: mi.Scene) -> list[str]:
    """What mvpt does not take from a Mitsuba scene, one line each: its integrator
    (mvpt traces its own paths) and participating media (none)."""
    out = []
    integrator = scene.integrator()
    if integrator is not None:
        depth = re.search(r"max_depth = (-?\d+)", str(integrator))
        depth = f", max_depth {depth[1]}" if depth else ""
        out.append(
            f"integrator {integrator.class_name()}{depth} not used: mvpt traces its own paths "
            "(--max-depth)"
        )
    media = {}
    for i, shape in enumerate(scene.shapes()):
        for medium in (shape.interior_medium(), shape.exterior_medium()):
            if medium is not None:
                media.setdefault(_object_name(medium), []).append(shape.id() or f"shape {i}")
    for medium, shapes in media.items():
        shown = ", ".join(repr(s) for s in shapes[:6]) + (" ..." if len(shapes) > 6 else "")
        out.append(
            f"medium {medium} of {shown} not rendered (mvpt has no participating media): "
            "surfaces only"
        )
    return out


def _object_name(obj) -> str:
    """A Mitsuba object as 'id' (Type), or (Type) where it has no id."""
    kind = obj.class_name()
    return f"{obj.id()!r} ({kind})" if obj.id() else f"({kind})"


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
    r"(?P<why>.*?)\s*\((?:line (?P<line>\d+), col (?P<col>\d+)|byte offset (?P<offset>\d+))\)"
)
#: Plugins that read a file of their own (a truncated one fails inside them).
_FILE_PLUGINS = ("obj", "ply", "serialized", "bitmap", "envmap")
_UNSET = re.compile(r"undefined parameter: \$(?P<name>\w+)")
_PLUGIN = re.compile(r'failed to instantiate (?P<kind>\w+) plugin of type "(?P<type>[^"]+)"')
_MISSING = re.compile(
    r'(?:^|[\s:])"(?P<file>[^"]+)"[^"]*?(?:file not found|No such file or directory|does not exist)'
)


def _xml_error(path: Path, exc: Exception) -> MvptError:
    """One-line MvptError ``FILE:LINE: reason`` for an exception from ``mi.load_file``."""
    text = " ".join(str(exc).split())
    if m := _PARSE.search(text):
        line, col, ends = _position(Path(m["file"]), m["line"], m["col"], m["offset"])
        why = f"{_NOISE.sub('', m['why'])} (column {col})"
        if ends:
            why = "the file is empty" if line == col == 1 else f"{why}; the file ends there"
            why += " (truncated?)"
        return MvptError(f"XML parse error: {why}", source=f"{m['file']}:{line}")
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
    plugin = _PLUGIN.search(why)
    what = f"{plugin['kind']} {plugin['type']!r}" if plugin else "the scene"
    if missing := _MISSING.search(why):
        folder = Path(m["file"]).parent if m else path.parent
        wanted = _filename_in_xml(Path(m["file"]) if m else path, missing["file"])
        if not (folder / wanted).is_file():
            return MvptError(
                f"{what} needs file {wanted!r}, which does not exist (looked for "
                f"{folder / wanted}; relative paths resolve from the XML file's folder)",
                source=src,
            )
    if plugin and plugin["type"] in _FILE_PLUGINS:  # (Mitsuba's readers may blame errno)
        reason = why[plugin.end() :].lstrip(": ")
        return MvptError(
            f"{what} could not read its file (truncated or malformed?): {reason}", source=src
        )
    return MvptError(why, source=src)


def _position(xml: Path, line, col, offset) -> tuple[int, int, bool]:
    """(line, column, whether the file ends there) of a parse error's place, given
    as line and column or as a byte offset."""
    try:
        data = xml.read_bytes()
    except OSError:
        return int(line or 0), int(col or 0), False
    if offset is not None:
        at = min(int(offset), len(data))
        line = data.count(b"\n", 0, at) + 1
        col = at - (data.rfind(b"\n", 0, at) + 1) + 1
    else:
        line, col = int(line), int(col)
        starts = [0] + [i + 1 for i, c in enumerate(data) if c == 0x0A]
        at = starts[line - 1] + col if line <= len(starts) else len(data)
    rest = data[at:].strip()
    # Truncated: nothing follows, or only the rest of a last line the file ends in
    # without closing it (a complete file ends with '>').
    return line, col, not rest or (b"\n" not in rest and not data.rstrip().endswith(b">"))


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
