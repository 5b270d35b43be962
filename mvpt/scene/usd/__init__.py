"""USD stages (``.usd``, ``.usda``, ``.usdc``, ``.usdz``) as Mitsuba scenes.

:func:`load_usd` opens the stage (:mod:`.stage`), walks its prims (instance
proxies expanded; invisible, ``guide`` and ``proxy`` subtrees left out) and
builds one Mitsuba scene from NumPy: meshes (:mod:`.geometry`, one Mitsuba
mesh per material GeomSubset, ids from prim paths: ``/World/Box`` ->
``World-Box``, :meth:`~mvpt.scene.importing.Names.path`), their materials
(:mod:`.materials`), UsdLux lights (:mod:`.lights`) and cameras
(:mod:`.cameras`).  Time-sampled transforms are
:class:`~mvpt.scene.animation.MatrixTrack` s, time-sampled points
:class:`~mvpt.scene.animation.VertexTrack` s, an animated first camera a
:class:`~mvpt.scene.animation.CameraTrack`; times are seconds, timeCode /
timeCodesPerSecond.

The stage's coordinates are kept as authored: mvpt has no fixed up (cameras
carry theirs), so a Z-up stage stays Z-up and its positions are the file's;
only environment maps turn their pole to the up axis.  ``metersPerUnit`` is
read but not applied: mvpt renders in the stage's units (camera lenses, in
tenths of a unit, are converted).  The result is an
:class:`~mvpt.scene.importing.ImportedScene`; what cannot be mapped is one
line each in its ``fallbacks``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...errors import MvptError
from ..animation import Animation, MatrixTrack, VertexTrack
from ..importing import Fallbacks, ImportedScene, Names
from ..meshes import mitsuba_mesh
from . import cameras, geometry, lights
from .materials import Materials
from .stage import USD_SUFFIXES, Clock, Diagnostics, open_stage
from .textures import Textures

__all__ = ["USD_SUFFIXES", "load_usd"]

#: Scene-dict key of the environment emitter (no prim id starts with "-").
ENVIRONMENT_ID = "-environment"
#: Prim types with nothing to render of their own (their children are walked).
_SILENT = {
    "",
    "Xform",
    "Scope",
    "Material",
    "Shader",
    "NodeGraph",
    "GeomSubset",
    "RenderSettings",
    "RenderProduct",
    "RenderVar",
    "RenderPass",
    "SkelAnimation",
    "BlendShape",
}
#: Gprims built as meshes.
_MESHES = {"Mesh", "Cube", "Sphere"}


def load_usd(path: str | Path, envmap: str | None = None) -> ImportedScene:
    """Load a USD stage; ``envmap`` (an EXR/HDR file) lights a stage without a dome
    light.  Lights are one line each ("RectLight /World/Key: rectangle area light,
    ..."), materials too ("/World/Looks/Wood: principled, ...")."""
    import mitsuba as mi
    from pxr import Usd, UsdGeom, UsdLux, UsdSkel

    path = Path(path)
    source = str(path)
    diagnostics = Diagnostics()  # USD's warnings: fallback lines, not stderr
    stage = open_stage(path)
    fallbacks = Fallbacks()
    ids = Names()  # shape and emitter ids from prim paths
    clock = Clock(stage)
    up_axis = str(UsdGeom.GetStageUpAxis(stage))
    materials = Materials(source, fallbacks, Textures(source, fallbacks))
    entries: dict[str, object] = {}
    tracks: list = []
    camera_prims: list = []
    settings_prims: list = []
    environment = None
    emitters = 0
    light_lines: list[str] = []

    walk = iter(Usd.PrimRange.Stage(stage, Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)))
    for prim in walk:
        kind = str(prim.GetTypeName())
        if prim.IsA(UsdGeom.Imageable):
            image = UsdGeom.Imageable(prim)
            hidden = image.GetVisibilityAttr().Get(clock.rest_code) == UsdGeom.Tokens.invisible
            if hidden or image.GetPurposeAttr().Get() in (
                UsdGeom.Tokens.guide,
                UsdGeom.Tokens.proxy,
            ):
                walk.PruneChildren()
                continue
        if kind in _MESHES:
            pieces = _mesh(prim, clock, materials, ids, source, fallbacks)
            for piece, mesh, emissive in pieces:
                entries[piece.id] = mesh
                emitters += emissive
                track = _track(prim, piece, clock, fallbacks)
                if track is not None:
                    tracks.append(track)
            if prim.HasAPI(UsdSkel.BindingAPI):
                fallbacks.add("UsdSkel skinning is not mapped: the rest pose", prim.GetPath())
        elif kind == "Camera":
            camera_prims.append(prim)
        elif kind == "RenderSettings":
            settings_prims.append(prim)
        elif kind in lights.LIGHT_TYPES:
            if clock.xform_codes(prim) is not None:
                fallbacks.add("an animated light is not mapped: its rest pose", prim.GetPath())
            entry = lights.light(prim, clock.world(prim), clock.rest_code, up_axis, fallbacks)
            if entry is None:
                continue
            emitters += 1
            light_lines.append(lights.describe(prim, entry))
            if kind in lights.DOME_TYPES:
                if environment is not None:
                    fallbacks.add("a second dome light is not mapped: left out", prim.GetPath())
                    emitters -= 1
                else:
                    environment = entry
            else:
                entries[ids.path(prim.GetPath())] = entry
        elif prim.HasAPI(UsdLux.LightAPI) or kind.endswith("Light") or kind == "PointInstancer":
            fallbacks.add(f"{kind or 'a light'} is not mapped: left out", prim.GetPath())
            walk.PruneChildren()
        elif kind == "SkelRoot" or kind == "Skeleton":
            continue
        elif kind not in _SILENT:
            fallbacks.add(f"prim type {kind!r} is not mapped: left out", prim.GetPath())

    given = lights.envmap_file(envmap, up_axis)  # the file checked even where unused
    if given is not None and environment is not None:
        fallbacks.add(f"--envmap {Path(envmap).name} is not used: the stage has a dome light")
    elif given is not None:
        environment = given
        emitters += 1
    if environment is not None:
        entries[ENVIRONMENT_ID] = environment
    if emitters == 0:
        fallbacks.add(
            f"{path.name} has no lights, emissive materials or --envmap: the image is black"
        )

    try:
        # optimize=False: shapes that share a BSDF keep their own ids (animation tracks).
        scene = mi.load_dict({"type": "scene", **entries}, optimize=False)
    except RuntimeError as exc:  # pragma: no cover - the dicts are ours
        raise MvptError(
            f"cannot build the scene: {' '.join(str(exc).split())}", source=source
        ) from None

    settings = cameras.render_settings(stage, settings_prims)
    camera_prims = cameras.camera_prims(camera_prims, settings)
    observers = cameras.observers(camera_prims, clock, settings, fallbacks)
    camera_track = None
    if camera_prims:
        camera_track = cameras.camera_track(camera_prims[0], clock, observers[0], settings)
        for prim in camera_prims[1:]:
            if cameras.camera_track(prim, clock, observers[0], settings) is not None:
                fallbacks.add(
                    "only the first camera's animation is mapped: its rest pose", prim.GetPath()
                )
    else:
        observers = [cameras.stage_framing_camera(stage, clock, up_axis == "Z")]
        fallbacks.add(f"{path.name} has no camera: one framing the stage's bounds is used")
    for line in diagnostics.lines():
        fallbacks.add(f"USD: {line}")
    animation = None
    if tracks or camera_track is not None:
        animation = Animation(imported=tuple(tracks), camera=camera_track)
    return ImportedScene(
        scene,
        observers,
        animation=animation,
        fallbacks=fallbacks.lines(),
        time_range=animation.time_range() if animation else None,
        lights=light_lines,
        materials=[f"{path}: {what}" for path, what in materials.summary.items()],
    )


def _mesh(prim, clock, materials: Materials, ids: Names, source: str, fallbacks) -> list:
    """(piece, mi.Mesh, 1 if emissive) per material part of a mesh prim."""
    import mitsuba as mi
    from pxr import UsdGeom, UsdLux

    topo = geometry.read_topology(prim, clock.world(prim), clock.rest_code, source, fallbacks)
    if topo is None:
        return []
    primvars = UsdGeom.PrimvarsAPI(prim)
    double_sided = bool(UsdGeom.Gprim(prim).GetDoubleSidedAttr().Get())
    display = _display(primvars, clock.rest_code)
    light = None
    if prim.HasAPI(UsdLux.MeshLightAPI):  # the mesh is a light: L (normalize: / its area)
        light = lights.emission(prim, clock.rest_code)
        if UsdLux.LightAPI(prim).GetNormalizeAttr().Get():
            light = light / max(geometry.area(topo), 1e-30)
        fallbacks.add("MeshLightAPI: emits L, its material's emission ignored", prim.GetPath())
    out = []
    for mesh_id, part_path, mask, material in _parts(prim, topo, clock.rest_code, ids):
        surface = materials.surface(material if material else None, double_sided, display)
        uvs = colors = None
        if surface.primvar or primvars.HasPrimvar("st"):
            name = surface.primvar or "st"
            uvs = geometry.primvar(topo, primvars.GetPrimvar(name), fallbacks, 2)
            if uvs is None and surface.primvar:
                fallbacks.add(f"no primvar {name!r} for its textures: uv (0, 0)", part_path)
                uvs = geometry.constant(topo, (0.0, 0.0))
        if surface.color_primvar:
            name = surface.color_primvar
            colors = geometry.primvar(topo, primvars.GetPrimvar(name), fallbacks, 3)
            if colors is None:
                fallbacks.add(f"no primvar {name!r}: grey", part_path)
                colors = geometry.constant(topo, (0.18, 0.18, 0.18))
        piece = geometry.build_piece(topo, mesh_id, part_path, mask, uvs, colors)
        if piece is None:
            continue
        props = mi.Properties()
        props["bsdf"] = surface.bsdf
        radiance = surface.emission
        if light is not None:
            radiance = {"type": "rgb", "value": [float(c) for c in light]}
        if radiance is not None:
            props["emitter"] = mi.load_dict({"type": "area", "radiance": radiance})
        mesh = mitsuba_mesh(
            piece.id, piece.positions, piece.faces, props, piece.normals, piece.uvs, piece.colors
        )
        out.append((piece, mesh, int(radiance is not None)))
    return out


def _display(primvars, code: float):
    """A mesh's displayColor: a constant RGB, "varying" (per face or vertex) or None."""
    color = primvars.GetPrimvar("displayColor")
    if not color or not color.HasValue():
        return None
    values = np.asarray(color.Get(code), dtype=np.float64).reshape(-1, 3)
    if len(values) == 0:
        return None
    if color.GetInterpolation() == "constant" or len(values) == 1:
        return tuple(float(c) for c in values[0])
    return "varying"


def _parts(prim, topo, code: float, ids: Names) -> list:
    """(Mitsuba id, path, triangle mask, bound material) of a mesh's material
    GeomSubsets (a face in two subsets goes to the first) and of the faces in
    none (mask None: all of them)."""
    from pxr import UsdGeom, UsdShade

    binding = UsdShade.MaterialBindingAPI(prim)
    parts = []
    assigned = np.zeros(len(topo.triangles), dtype=bool)
    if prim.IsA(UsdGeom.Mesh):
        for subset in binding.GetMaterialBindSubsets():
            faces = np.asarray(subset.GetIndicesAttr().Get(code) or [], dtype=np.int64)
            mask = np.isin(topo.triangle_face, faces) & ~assigned
            assigned |= mask
            material = UsdShade.MaterialBindingAPI(subset.GetPrim()).ComputeBoundMaterial()[0]
            parts.append((ids.path(subset.GetPath()), str(subset.GetPath()), mask, material))
    rest = None if not assigned.any() else ~assigned
    material = binding.ComputeBoundMaterial()[0]
    parts.append((ids.path(prim.GetPath()), str(prim.GetPath()), rest, material))
    return parts


def _track(prim, piece, clock: Clock, fallbacks: Fallbacks):
    """The piece's animation: time-sampled points (VertexTrack), else a time-sampled
    transform (MatrixTrack), else None."""
    from pxr import UsdGeom

    xform_codes = clock.xform_codes(prim)
    if prim.IsA(UsdGeom.Mesh):
        attr = UsdGeom.Mesh(prim).GetPointsAttr()
        samples = attr.GetTimeSamples()
        if attr.ValueMightBeTimeVarying() and samples:
            first, last = (len(attr.Get(c)) for c in (samples[0], samples[-1]))
            if first != last:
                fallbacks.add("the point count changes over time: static", prim.GetPath())
                return None
            codes = clock.key_codes(set(samples) | set(xform_codes or ()))

            def positions(t: float, prim=prim, piece=piece) -> np.ndarray:
                code = t * clock.per_second
                points = geometry.points_at(prim, code)
                return geometry.world_positions(piece, points, clock.world(prim, code))

            return VertexTrack(piece.id, positions, tuple(clock.seconds(c) for c in codes))
    if xform_codes is None:
        return None

    def matrix(t: float, prim=prim) -> np.ndarray:
        return clock.world_at(prim, t)

    times = tuple(clock.seconds(c) for c in xform_codes)
    return MatrixTrack(piece.id, matrix, clock.world(prim), times)
