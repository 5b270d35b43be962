"""USD stages (``.usd``, ``.usda``, ``.usdc``, ``.usdz``) as Mitsuba scenes.

:func:`load_usd` opens the stage (:mod:`.stage`), walks its prims (instance
proxies expanded; invisible, ``guide`` and ``proxy`` subtrees left out) and
builds one Mitsuba scene from NumPy: meshes (:mod:`.geometry`, one Mitsuba
mesh per material GeomSubset, ids from prim paths: ``/World/Box`` ->
``World-Box``), their materials (:mod:`.materials`), UsdLux lights
(:mod:`.lights`) and cameras (:mod:`.cameras`).  Time-sampled transforms are
:class:`~mvpt.scene.animation.MatrixTrack` s, time-sampled points
:class:`~mvpt.scene.animation.VertexTrack` s, an animated first camera a
:class:`~mvpt.scene.animation.CameraTrack`; times are seconds, timeCode /
timeCodesPerSecond.

The stage's coordinates are kept as authored: mvpt has no fixed up (cameras
carry theirs), so a Z-up stage stays Z-up and its positions are the file's;
only environment maps turn their pole to the up axis.  ``metersPerUnit`` is
read but not applied: mvpt renders in the stage's units (camera lenses, in
tenths of a unit, are converted).  What cannot be mapped is one line each in
:attr:`UsdScene.fallbacks`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...errors import MvptError
from ...observers import Observer
from ..animation import Animation, MatrixTrack, VertexTrack
from . import cameras, geometry, lights
from .materials import Materials
from .stage import USD_SUFFIXES, Clock, Fallbacks, mitsuba_id, open_stage
from .textures import Textures

__all__ = ["USD_SUFFIXES", "UsdScene", "load_usd"]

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


@dataclass
class UsdScene:
    """A loaded stage: the Mitsuba scene, its cameras, animation and fallbacks."""

    scene: object  # mi.Scene
    cameras: list[Observer]
    animation: Animation | None
    fallbacks: list[str] = field(default_factory=list)


def load_usd(path: str | Path, envmap: str | None = None) -> UsdScene:
    """Load a USD stage; ``envmap`` (an EXR/HDR file) lights a stage without a dome light."""
    import mitsuba as mi
    from pxr import Usd, UsdGeom, UsdLux, UsdSkel

    path = Path(path)
    source = str(path)
    stage, warnings = open_stage(path)
    fallbacks = Fallbacks()
    clock = Clock(stage)
    up_axis = str(UsdGeom.GetStageUpAxis(stage))
    materials = Materials(source, fallbacks, Textures(source, fallbacks))
    entries: dict[str, object] = {}
    tracks: list = []
    camera_prims: list = []
    environment = None
    emitters = 0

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
            pieces = _mesh(prim, clock, materials, source, fallbacks)
            for piece, mesh, emissive in pieces:
                entries[piece.id] = mesh
                emitters += emissive
                track = _track(prim, piece, clock, fallbacks)
                if track is not None:
                    tracks.append(track)
            if prim.HasAPI(UsdSkel.BindingAPI):
                fallbacks.add(prim.GetPath(), "UsdSkel skinning is not mapped: the rest pose")
        elif kind == "Camera":
            camera_prims.append(prim)
        elif kind in lights.LIGHT_TYPES:
            if clock.xform_codes(prim) is not None:
                fallbacks.add(prim.GetPath(), "an animated light is not mapped: its rest pose")
            item = lights.light(prim, clock.world(prim), clock.rest_code, up_axis, fallbacks)
            if item is None:
                continue
            key, entry = item
            emitters += 1
            if key == "environment":
                if environment is not None:
                    fallbacks.add(prim.GetPath(), "a second dome light is not mapped: left out")
                    emitters -= 1
                else:
                    environment = entry
            else:
                entries[key] = entry
        elif prim.HasAPI(UsdLux.LightAPI) or kind.endswith("Light") or kind == "PointInstancer":
            fallbacks.add(prim.GetPath(), f"{kind or 'a light'} is not mapped: left out")
            walk.PruneChildren()
        elif kind == "SkelRoot" or kind == "Skeleton":
            continue
        elif kind not in _SILENT:
            fallbacks.add(prim.GetPath(), f"prim type {kind!r} is not mapped: left out")

    if environment is None and envmap is not None:
        if not Path(envmap).is_file():
            raise MvptError(f"no such file: {envmap}", key="envmap")
        environment = lights.envmap_file(envmap, up_axis)
        emitters += 1
    if environment is not None:
        entries[ENVIRONMENT_ID] = environment
    if emitters == 0:
        fallbacks.add(
            "",
            f"{path.name} has no lights, emissive materials or --envmap: the image is black",
        )

    try:
        scene = mi.load_dict({"type": "scene", **entries})
    except RuntimeError as exc:  # pragma: no cover - the dicts are ours
        raise MvptError(
            f"cannot build the scene: {' '.join(str(exc).split())}", source=source
        ) from None

    settings = cameras.render_settings(stage)
    camera_prims = cameras.camera_prims(stage, camera_prims, settings)
    observers = cameras.observers(camera_prims, clock, settings, fallbacks)
    camera_track = None
    if camera_prims:
        camera_track = cameras.camera_track(camera_prims[0], clock, observers[0], settings)
        for prim in camera_prims[1:]:
            if cameras.camera_track(prim, clock, observers[0], settings) is not None:
                fallbacks.add(
                    prim.GetPath(), "only the first camera's animation is mapped: its rest pose"
                )
    else:
        observers = [cameras.framing_camera(stage, clock, up_axis)]
        fallbacks.add("", f"{path.name} has no camera: one framing the stage's bounds is used")
    for line in warnings:
        fallbacks.add("", f"USD: {' '.join(line.split())}")
    animation = None
    if tracks or camera_track is not None:
        animation = Animation(imported=tuple(tracks), camera=camera_track)
    return UsdScene(scene, observers, animation, fallbacks.lines)


def _mesh(prim, clock, materials: Materials, source: str, fallbacks) -> list:
    """(piece, mi.Mesh, 1 if emissive) per material part of a mesh prim."""
    import mitsuba as mi
    from pxr import UsdGeom, UsdShade

    world = clock.world(prim)
    topo = geometry.read_topology(prim, world, clock.rest_code, source, fallbacks)
    if topo is None:
        return []
    primvars = UsdGeom.PrimvarsAPI(prim)
    double_sided = bool(UsdGeom.Gprim(prim).GetDoubleSidedAttr().Get())
    display = None
    color = primvars.GetPrimvar("displayColor")
    if color and color.HasValue():
        values = np.asarray(color.Get(clock.rest_code), dtype=np.float64).reshape(-1, 3)
        if color.GetInterpolation() == "constant" or len(values) == 1:
            display = tuple(float(c) for c in values[0]) if len(values) else None
        else:
            display = "varying"

    parts = []  # (id, path, triangle mask, material)
    binding = UsdShade.MaterialBindingAPI(prim)
    assigned = np.zeros(len(topo.triangles), dtype=bool)
    if prim.IsA(UsdGeom.Mesh):
        for subset in binding.GetMaterialBindSubsets():
            faces = np.asarray(subset.GetIndicesAttr().Get(clock.rest_code) or [], dtype=np.int64)
            mask = np.isin(topo.triangle_face, faces) & ~assigned
            assigned |= mask
            material = UsdShade.MaterialBindingAPI(subset.GetPrim()).ComputeBoundMaterial()[0]
            parts.append((mitsuba_id(subset.GetPath()), str(subset.GetPath()), mask, material))
    rest = None if not assigned.any() else ~assigned
    parts.append(
        (mitsuba_id(prim.GetPath()), str(prim.GetPath()), rest, binding.ComputeBoundMaterial()[0])
    )

    out = []
    for mesh_id, part_path, mask, material in parts:
        surface = materials.surface(material if material else None, double_sided, display)
        uvs = None
        if surface.primvar or primvars.HasPrimvar("st"):
            name = surface.primvar or "st"
            uvs = geometry.primvar(topo, primvars.GetPrimvar(name), fallbacks, 2)
            if uvs is None and surface.primvar:
                fallbacks.add(part_path, f"no primvar {name!r} for its textures: uv (0, 0)")
                uvs = geometry.Primvar(
                    np.zeros((1, 2)), np.zeros(len(topo.corner_point), np.int64), "constant"
                )
        colors = None
        if surface.color_primvar:
            colors = geometry.primvar(
                topo, primvars.GetPrimvar(surface.color_primvar), fallbacks, 3
            )
            if colors is None:
                fallbacks.add(part_path, f"no primvar {surface.color_primvar!r}: grey")
                colors = geometry.Primvar(
                    np.full((1, 3), 0.18), np.zeros(len(topo.corner_point), np.int64), "constant"
                )
        piece = geometry.build_piece(topo, mesh_id, part_path, mask, uvs, colors)
        if piece is None:
            continue
        props = mi.Properties()
        props["bsdf"] = surface.bsdf
        if surface.emission is not None:
            props["emitter"] = mi.load_dict({"type": "area", "radiance": surface.emission})
        out.append((piece, geometry.mitsuba_mesh(piece, props), int(surface.emission is not None)))
    return out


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
                fallbacks.add(prim.GetPath(), "the point count changes over time: static")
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
