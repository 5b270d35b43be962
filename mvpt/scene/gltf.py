"""glTF 2.0 scenes (``.gltf``, ``.glb``) as Mitsuba scenes, cameras and animation.

:func:`load_gltf` walks the default scene's node tree and makes

* one Mitsuba mesh per (node, primitive): vertices in world space (the node's
  world matrix M; normals by M^-T; winding reversed where det M < 0, spec
  3.7.4), id from the node's name (:class:`~mvpt.scene.importing.Names`),
  its material from :mod:`mvpt.scene.gltf_materials`;
* one observer per perspective camera: glTF cameras look down their local -Z
  with +Y up; mvpt's ``fov`` is horizontal, fov_x = 2 atan(tan(yfov / 2) W / H)
  for a film of ``aspectRatio`` (W x H = 256 a x 256; 256 x 256 without one);
* ``KHR_lights_punctual`` lights: photometric units over 683 lm/W as
  Blender's importer converts them (:data:`LUMENS_PER_WATT`): a point or spot
  light of I cd is Mitsuba's ``point``/``spot`` of I / 683 W/sr, a directional
  light of E lux a ``directional`` of E / 683 W/m^2; spots shine down local -Z
  with Mitsuba's linear falloff from ``innerConeAngle`` to ``outerConeAngle``;
* the animation chosen (``--animation NAME``, else the first) as
  imported tracks (:mod:`mvpt.scene.animation`): a ``MatrixTrack`` per rigid
  mesh under a moving node, a ``VertexTrack`` per skinned or morphing mesh
  (:mod:`mvpt.scene.gltf_animation`), a ``CameraTrack`` for the first camera
  if it moves.  Geometry and cameras are loaded as posed at the start of that
  animation, and camera shutters are the instant at its start.

What cannot be mapped is said once each (``LoadedScene.fallbacks``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import MvptError
from ..observers import Observer
from .animation import Animation, CameraTrack, MatrixTrack, VertexTrack
from .gltf_animation import (
    NodePoses,
    animation_names,
    morphed,
    read_clip,
    read_skin,
    skinned,
)
from .gltf_data import GltfFile, read_gltf
from .gltf_materials import Materials, emitter
from .importing import Fallbacks, ImportedScene, Names, envmap_emitter, framing_camera
from .meshes import front_faces, mitsuba_mesh, transform_normals, transform_points

#: Lumens per watt between glTF's photometric lights and Mitsuba's radiometric
#: ones (Blender's glTF importer's PBR_WATTS_TO_LUMENS, which makes a Blender
#: scene render as bright relative to its emissive surfaces as in Blender).
LUMENS_PER_WATT = 683.0
#: Extensions this importer maps; any other one in ``extensionsUsed`` is said once.
EXTENSIONS = (
    "KHR_lights_punctual",
    "KHR_materials_emissive_strength",
    "KHR_materials_transmission",
    "KHR_materials_ior",
    "KHR_texture_transform",
    "KHR_mesh_quantization",
)
FILM_HEIGHT = 256
#: Primitive modes (spec 3.7.2.1) mvpt renders: triangles, strips and fans.
TRIANGLES, STRIP, FAN = 4, 5, 6


def load_gltf(path: Path, animation: str | None = None, envmap: str | None = None) -> ImportedScene:
    """Load a glTF file (see the module's docstring): the animation called
    ``animation`` (None: the first), lit also by the ``envmap`` file.

    What the checks of :mod:`mvpt.scene.gltf_data` do not name (a JSON value of
    the wrong type, Mitsuba refusing a mesh) is still one line naming the file."""
    try:
        return _load(path, animation, envmap)
    except (TypeError, ValueError, KeyError, IndexError, AttributeError, RuntimeError) as e:
        why = " ".join(str(e).split()) or type(e).__name__
        raise MvptError(f"cannot read this glTF file: {why}", source=str(path)) from e


def _load(path: Path, animation_name: str | None, envmap: str | None) -> ImportedScene:
    import mitsuba as mi

    gltf = read_gltf(path)
    fallbacks = Fallbacks()
    required = set(gltf.doc.get("extensionsRequired", []))
    for ext in gltf.doc.get("extensionsUsed", []):
        if ext not in EXTENSIONS:
            needed = " (the file requires it)" if ext in required else ""
            fallbacks.add(f"extension {ext} not supported{needed}: ignored", "the file")
    clip = read_clip(gltf, animation_name, fallbacks)
    poses = NodePoses(gltf, clip, fallbacks)
    builder = _Builder(gltf, poses, clip, fallbacks)
    for node, node_path in _walk(gltf):
        builder.node(node, node_path)

    scene_dict: dict[str, Any] = {"type": "scene", **builder.shapes, **builder.lights}
    env = envmap_emitter(envmap)
    if env is not None:
        scene_dict[builder.ids.take("envmap", "envmap")] = env
    if not builder.emissive and not builder.lights and env is None:
        fallbacks.add(
            "no light (no KHR_lights_punctual, emissive material or --envmap)", "the file"
        )
    scene = mi.load_dict(scene_dict)
    cameras = builder.cameras or [_framing_camera(scene, fallbacks)]
    animation = None
    if builder.tracks or builder.camera_track is not None:
        animation = Animation(imported=tuple(builder.tracks), camera=builder.camera_track)
    return ImportedScene(
        scene,
        cameras,
        animation=animation,
        fallbacks=fallbacks.lines(),
        animations=animation_names(gltf),
        time_range=(clip.start, clip.end) if clip else None,
        lights=builder.light_lines,
        materials=[f"{m.name}: {m.summary}" for m in builder.materials.all()],
    )


def _walk(gltf: GltfFile):
    """(node index, path "/a/b") of every node of the default scene, depth first."""
    scenes = gltf.items("scenes")
    if scenes:
        scene = gltf.item("scenes", gltf.doc.get("scene", 0), "scene")
        roots = scene.get("nodes", [])
    else:  # no scenes: every node that is no child (spec 3.5.1 leaves this open)
        children = {c for n in gltf.items("nodes") for c in n.get("children", [])}
        roots = [i for i in range(len(gltf.items("nodes"))) if i not in children]
    stack = [(r, "") for r in reversed(roots)]
    seen = set()
    while stack:
        index, parent = stack.pop()
        node = gltf.item("nodes", index, f"{parent or 'scene'} children")
        if index in seen:
            raise gltf.error(f"nodes[{index}] appears twice in the scene (a cycle?)")
        seen.add(index)
        path = f"{parent}/{node.get('name') or f'nodes[{index}]'}"
        yield index, path
        stack += [(c, path) for c in reversed(node.get("children", []))]


class _Builder:
    """The Mitsuba objects of one glTF file, node by node."""

    def __init__(self, gltf: GltfFile, poses: NodePoses, clip, fallbacks: Fallbacks):
        self.gltf, self.poses, self.clip, self.fallbacks = gltf, poses, clip, fallbacks
        self.rest = clip.start if clip else None  # the time everything is loaded at
        self.materials = Materials(gltf, fallbacks)
        self.ids, self.camera_names = Names(), Names()
        self.shapes: dict[str, Any] = {}
        self.lights: dict[str, dict] = {}
        self.light_lines: list[str] = []
        self.cameras: list[Observer] = []
        self.camera_track: CameraTrack | None = None
        self.tracks: list[MatrixTrack | VertexTrack] = []
        self.emissive = False

    def node(self, index: int, path: str) -> None:
        node = self.gltf.items("nodes")[index]
        for ext in node.get("extensions", {}):
            if ext != "KHR_lights_punctual":
                self.fallbacks.add(f"node extension {ext} not supported: ignored", path)
        if "mesh" in node:
            mesh = self.gltf.item("meshes", node["mesh"], path)
            prims = mesh.get("primitives", [])
            base = node.get("name") or mesh.get("name")
            for j, prim in enumerate(prims):
                sid = self.ids.take(base if len(prims) == 1 else f"{base}-{j}", f"node{index}")
                self.primitive(index, node, mesh, prim, sid, f"{path} primitive {j}")
        if "camera" in node:
            self.camera(index, node, path)
        light = node.get("extensions", {}).get("KHR_lights_punctual")
        if light is not None:
            self.light(index, light.get("light"), path)

    # -- meshes -------------------------------------------------------------

    def primitive(self, index: int, node: dict, mesh: dict, prim: dict, sid: str, where: str):
        import mitsuba as mi

        gltf, fallbacks = self.gltf, self.fallbacks
        if "KHR_draco_mesh_compression" in prim.get("extensions", {}):
            fallbacks.add("Draco-compressed primitive not supported: skipped", where)
            return
        mode = prim.get("mode", TRIANGLES)
        if mode not in (TRIANGLES, STRIP, FAN):
            fallbacks.add("points or lines primitive (no surface): skipped", where)
            return
        attrs = prim.get("attributes", {})
        if "POSITION" not in attrs:
            raise gltf.error(f"{where} has no POSITION attribute")
        positions = gltf.accessor(attrs["POSITION"], f"{where} POSITION")[:, :3].astype(np.float64)
        count = len(positions)
        if "indices" in prim:
            indices = gltf.accessor(prim["indices"], f"{where} indices")[:, 0].astype(np.int64)
        else:
            indices = np.arange(count)
        faces = _triangles(indices, mode)
        if len(faces) == 0:
            fallbacks.add("primitive without triangles: skipped", where)
            return
        if faces.max() >= count:
            raise gltf.error(f"{where}: indices refer to vertices past its {count}")
        normals = uvs = None
        if "NORMAL" in attrs:
            normals = gltf.accessor(attrs["NORMAL"], f"{where} NORMAL")[:, :3].astype(np.float64)
        if "TEXCOORD_0" in attrs:
            uvs = gltf.accessor(attrs["TEXCOORD_0"], f"{where} TEXCOORD_0")[:, :2]
        if "COLOR_0" in attrs:
            fallbacks.add("vertex colours (COLOR_0) ignored", where)
        for arr, name in ((normals, "NORMAL"), (uvs, "TEXCOORD_0")):
            if arr is not None and len(arr) != count:
                raise gltf.error(f"{where}: {name} has {len(arr)} entries for {count} vertices")

        targets = [
            gltf.accessor(t["POSITION"], f"{where} target {k}")[:, :3].astype(np.float64)
            if "POSITION" in t
            else np.zeros_like(positions)
            for k, t in enumerate(prim.get("targets", []))
        ]
        skin = None
        if "skin" in node:
            skin = read_skin(gltf, node["skin"], attrs, count, where)
        poses, rest = self.poses, self.rest

        def world_positions(t):
            p = morphed(positions, targets, poses.weights(index, mesh, t, len(targets)))
            if skin is not None:
                return skinned(skin, poses, p, t)
            return transform_points(poses.world(index, t), p)

        world = poses.world(index, rest)
        weight_channel = bool(targets) and poses.has_weight_channel(index)
        deforms = skin is not None or weight_channel
        if skin is not None:
            moves = weight_channel or any(poses.moves(j) for j in skin.joints)
        else:
            moves = weight_channel or poses.moves(index)
        v = world_positions(rest)
        given = normals is not None  # without NORMAL: flat normals (spec 3.7.2.1)
        if deforms or any(poses.weights(index, mesh, rest, len(targets))):
            normals = None  # Mitsuba computes smooth ones from the posed vertices
        elif normals is not None:
            normals = transform_normals(world, normals)
        if skin is None:  # skinned vertices are posed by their joints, not by ``world``
            faces = front_faces(faces, world)

        material = self.materials.get(prim.get("material"), where)
        props = mi.Properties()
        props["bsdf"] = material.bsdf
        light = emitter(material)
        if light is not None:
            props["emitter"] = light
            self.emissive = True
        shape = mitsuba_mesh(sid, v, faces, props, normals, uvs, smooth=given)
        self.shapes[sid] = shape

        if moves and self.clip is not None:
            times = self.clip.times
            if deforms:
                self.tracks.append(VertexTrack(sid, world_positions, times))
            else:
                self.tracks.append(
                    MatrixTrack(sid, lambda t, n=index: poses.world(n, t), world, times)
                )

    # -- cameras and lights -------------------------------------------------

    def camera(self, index: int, node: dict, path: str) -> None:
        cam = self.gltf.item("cameras", node["camera"], path)
        if cam.get("type") != "perspective":
            self.fallbacks.add(f"{cam.get('type')} camera not supported: skipped", path)
            return
        p = cam.get("perspective", {})
        yfov = p.get("yfov")
        if not isinstance(yfov, int | float) or not 0 < yfov < math.pi:
            raise self.gltf.error(f"{path}: camera yfov must lie in (0, pi), got {yfov!r}")
        aspect = p.get("aspectRatio")
        width = max(1, round(FILM_HEIGHT * aspect)) if aspect else FILM_HEIGHT
        fov = math.degrees(2 * math.atan(math.tan(yfov / 2) * width / FILM_HEIGHT))
        if fov >= 180.0:
            raise self.gltf.error(f"{path}: camera is wider than 180 degrees (yfov, aspectRatio)")
        name = self.camera_names.take(node.get("name") or cam.get("name"), f"camera{index}")

        def pose(t):
            m = self.poses.world(index, t)
            origin = m[:3, 3]
            forward = -m[:3, 2] / np.linalg.norm(m[:3, 2])
            up = m[:3, 1] / np.linalg.norm(m[:3, 1])
            return _vec(origin), _vec(origin + forward), _vec(up), None

        origin, target, up, _ = pose(self.rest)
        shutter = {} if self.rest is None else {"t0": self.rest, "t1": self.rest}
        near = float(p.get("znear", 1e-2))
        obs = Observer(name, origin, target, up, fov, width, FILM_HEIGHT, near_clip=near, **shutter)
        if self.poses.moves(index) and self.clip is not None:
            if not self.cameras:
                self.camera_track = CameraTrack(pose, self.clip.times)
            else:
                self.fallbacks.add(
                    "camera moves, but only the first camera's motion drives the frames rig: "
                    "rendered where it is at the start",
                    path,
                )
        self.cameras.append(obs)

    def light(self, index: int, light_index, path: str) -> None:
        punctual = self.gltf.doc.get("extensions", {}).get("KHR_lights_punctual", {})
        lights = punctual.get("lights", [])
        if not isinstance(light_index, int) or not 0 <= light_index < len(lights):
            raise self.gltf.error(f"{path} refers to light {light_index}, which does not exist")
        light = lights[light_index]
        kind = light.get("type")
        m = self.poses.world(index, self.rest)
        position = m[:3, 3]
        direction = m[:3, :3] @ np.array([0.0, 0.0, -1.0])
        direction /= np.linalg.norm(direction)
        power = np.asarray(light.get("color", (1.0, 1.0, 1.0)), dtype=np.float64)
        power = power * float(light.get("intensity", 1.0)) / LUMENS_PER_WATT
        rgb = {"type": "rgb", "value": [float(c) for c in power]}
        name = self.ids.take(light.get("name") or node_name(self.gltf, index), f"light{index}")
        if "range" in light:
            self.fallbacks.add("light range ignored (inverse-square falloff everywhere)", path)
        if self.poses.moves(index):
            self.fallbacks.add("light moves: rendered where it is at the start", path)
        where = "(" + ", ".join(f"{c:.3g}" for c in position) + ")"
        if kind == "point":
            self.lights[name] = {"type": "point", "position": position.tolist(), "intensity": rgb}
            line = f"point '{name}' at {where}, {power.max():.4g} W/sr"
        elif kind == "spot":
            import mitsuba as mi

            spot = light.get("spot", {})
            outer = math.degrees(float(spot.get("outerConeAngle", math.pi / 4)))
            inner = min(math.degrees(float(spot.get("innerConeAngle", 0.0))), outer * (1 - 1e-4))
            up = m[:3, 1] if abs(m[:3, 1] @ direction) < 0.999 else m[:3, 0]
            to_world = mi.ScalarTransform4f().look_at(
                position.tolist(), (position + direction).tolist(), up.tolist()
            )
            self.lights[name] = {
                "type": "spot",
                "to_world": to_world,
                "intensity": rgb,
                "cutoff_angle": outer,
                "beam_width": inner,
            }
            line = f"spot '{name}' at {where}, {power.max():.4g} W/sr, cone {inner:.3g}-{outer:.3g}"
        elif kind == "directional":
            self.lights[name] = {
                "type": "directional",
                "direction": direction.tolist(),
                "irradiance": rgb,
            }
            line = f"directional '{name}', {power.max():.4g} W/m^2"
        else:
            self.fallbacks.add(f"light type {kind!r} not supported: skipped", path)
            return
        self.light_lines.append(line)


def _vec(a) -> tuple[float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]))


def node_name(gltf: GltfFile, index: int) -> str | None:
    return gltf.items("nodes")[index].get("name")


def _triangles(indices: np.ndarray, mode: int) -> np.ndarray:
    """(F, 3) vertex indices of a triangle list, strip or fan (spec 3.7.2.1)."""
    if mode == TRIANGLES:
        n = len(indices) // 3 * 3
        return indices[:n].reshape(-1, 3)
    k = np.arange(max(len(indices) - 2, 0))
    if mode == STRIP:  # every other triangle reversed, to keep the winding
        even = k % 2 == 0
        a, b, c = indices[k], indices[k + 1], indices[k + 2]
        return np.stack([a, np.where(even, b, c), np.where(even, c, b)], axis=1)
    return np.stack([np.full_like(k, indices[0]), indices[k + 1], indices[k + 2]], axis=1)


def _framing_camera(scene, fallbacks: Fallbacks) -> Observer:
    """A camera on +Z of the scene's bounding box, looking down -Z at its centre, that
    frames it (for files without a camera)."""
    box = scene.bbox()
    fallbacks.add("no perspective camera: one on +Z framing the scene's bounds", "the file")
    return framing_camera(np.array(box.min), np.array(box.max), fov=40.0)
