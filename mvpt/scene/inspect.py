"""What a loaded scene would render: cameras, lights, materials, animation, fallbacks.

:func:`summary` reads a :class:`~mvpt.scene.loader.LoadedScene` and its Mitsuba
scene (whatever file format it came from) into plain, JSON-ready data;
:func:`format_summary` writes that as text (``mvpt inspect FILE``; ``--json``
prints the data).  Nothing is rendered.  Lights and materials are Mitsuba's
objects (plugin types and ids; Mitsuba's XML loader merges the meshes that
share a BSDF into one, without their ids); where the importer said what they
came from (``LoadedScene.lights`` and ``.materials``), those lines are listed too.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from ..observers import Observer
from .animation import Animation, MatrixTrack

if TYPE_CHECKING:  # pragma: no cover
    import mitsuba as mi

    from .loader import LoadedScene

#: Mitsuba class names -> plugin names (the ``type`` of the XML), where they differ.
PLUGINS = {
    "AreaLight": "area",
    "PointLight": "point",
    "SpotLight": "spot",
    "DirectionalEmitter": "directional",
    "ConstantBackgroundEmitter": "constant",
    "EnvironmentMapEmitter": "envmap",
    "SunskyEmitter": "sunsky",
    "DirectionalArea": "directionalarea",
    "Projector": "projector",
    "SmoothDiffuse": "diffuse",
    "SmoothPlastic": "plastic",
    "RoughPlastic": "roughplastic",
    "SmoothConductor": "conductor",
    "RoughConductor": "roughconductor",
    "SmoothDielectric": "dielectric",
    "RoughDielectric": "roughdielectric",
    "ThinDielectric": "thindielectric",
    "Principled": "principled",
    "PrincipledThin": "principledthin",
    "TwoSidedBRDF": "twosided",
    "MaskBSDF": "mask",
    "BlendBSDF": "blendbsdf",
    "Null": "null",
    "BumpMap": "bumpmap",
    "NormalMap": "normalmap",
    "PolarizedPlastic": "pplastic",
    "Hair": "hair",
    "Measured": "measured",
}


def plugin(obj: Any) -> str:
    """The Mitsuba plugin name of an object (its class name where unknown)."""
    kind = obj.class_name()
    return PLUGINS.get(kind, kind)


def _round(x: float, digits: int = 4) -> float:
    return float(f"{x:.{digits}g}")


def camera_summary(cam: Observer) -> dict:
    """One camera: type, film, field of view, lens, shutter, pixel filter."""
    fov_y = 2 * math.degrees(math.atan(cam.tan_half_fov * cam.height / cam.width))
    pixel_filter: dict[str, Any] = {"type": cam.pixel_filter}
    if cam.pixel_filter == "gaussian":
        pixel_filter["stddev"] = cam.filter_stddev
    if cam.pixel_filter != "box":
        pixel_filter["sample_border"] = cam.sample_border
    return {
        "name": cam.name,
        "type": "thinlens" if cam.is_thin_lens else "perspective",
        "resolution": [cam.width, cam.height],
        "fov": _round(cam.fov),
        "fov_y": _round(fov_y),
        "lens": (
            {"aperture_radius": cam.aperture_radius, "focus_distance": cam.focus_distance}
            if cam.is_thin_lens
            else None
        ),
        "shutter": [cam.t0, cam.t1],
        "near_clip": cam.near_clip,
        "principal_point": list(cam.principal_point) if cam.principal_point else None,
        "origin": list(cam.origin),
        "target": list(cam.target),
        "up": list(cam.up),
        "pixel_filter": pixel_filter,
    }


def light_summary(scene: mi.Scene) -> list[dict]:
    """The scene's emitters: plugin type, id, and the shape of an area light."""
    out = []
    for emitter in scene.emitters():
        entry = {"type": plugin(emitter), "id": emitter.id() or None}
        shape = emitter.get_shape()
        if shape is not None:
            entry["shape"] = shape.id() or None
        out.append(entry)
    return out


def material_summary(scene: mi.Scene) -> tuple[list[dict], dict]:
    """(per BSDF: type, id, shapes and triangles; totals of the scene's shapes)."""
    by_bsdf: dict[int, dict] = {}
    shapes = triangles = analytic = 0
    for shape in scene.shapes():
        shapes += 1
        faces = int(shape.face_count()) if shape.is_mesh() else 0
        triangles += faces
        analytic += 0 if shape.is_mesh() else 1
        bsdf = shape.bsdf()
        key = bsdf.ptr if bsdf is not None else 0
        entry = by_bsdf.setdefault(
            key,
            {
                "type": plugin(bsdf) if bsdf is not None else None,
                "id": (bsdf.id() or None) if bsdf is not None else None,
                "shapes": [],
                "triangles": 0,
            },
        )
        entry["shapes"].append(shape.id() or f"({plugin(shape)})")
        entry["triangles"] += faces
    totals = {"shapes": shapes, "triangles": triangles, "analytic": analytic}
    return list(by_bsdf.values()), totals


def animation_summary(
    animation: Animation | None, names: tuple[str, ...], time_range: tuple | None
) -> dict:
    """Named animations of the file, the tracks of the one used, and its time range."""
    tracks: list[dict] = []
    camera = None
    if animation is not None:
        tracks += [{"kind": "rigid", "id": t.id, "keys": len(t.keys)} for t in animation.tracks]
        tracks += [{"kind": "mesh", "id": m.id, "keys": len(m.times)} for m in animation.meshes]
        for t in animation.imported:
            kind = "matrix" if isinstance(t, MatrixTrack) else "vertex"
            tracks.append({"kind": kind, "id": t.id, "keys": len(t.times)})
        if animation.camera is not None:
            camera = {"keys": len(animation.camera.keys)}
        if time_range is None:
            time_range = animation.time_range()
    return {
        "names": list(names),
        "tracks": tracks,
        "camera": camera,
        "time_range": list(time_range) if time_range is not None else None,
    }


def summary(loaded: LoadedScene) -> dict:
    """What ``loaded`` would render, as plain data (JSON-ready)."""
    materials, shapes = material_summary(loaded.scene)
    return {
        "scene": loaded.name,
        "source": loaded.source,
        "cameras": [camera_summary(c) for c in loaded.cameras],
        "lights": light_summary(loaded.scene),
        "light_notes": list(loaded.lights),
        "materials": materials,
        "material_notes": list(loaded.materials),
        "shapes": shapes,
        "animation": animation_summary(loaded.animation, loaded.animations, loaded.time_range),
        "fallbacks": list(loaded.fallbacks),
    }


# ---------------------------------------------------------------------------
# Text
# ---------------------------------------------------------------------------


def _name(value: str | None) -> str:
    return repr(value) if value else "(no id)"


def _filter_text(f: dict) -> str:
    if f["type"] == "box":
        return "box filter"
    text = f"{f['type']} filter" + (f" (stddev {f['stddev']:g})" if "stddev" in f else "")
    return text + ("" if f["sample_border"] else ", cut at the film's edge")


def _camera_text(c: dict) -> str:
    w, h = c["resolution"]
    lens = (
        f"thin lens r {c['lens']['aperture_radius']:g} focus {c['lens']['focus_distance']:g}"
        if c["lens"]
        else "pinhole"
    )
    t0, t1 = c["shutter"]
    shutter = f"shutter [{t0:g}, {t1:g}]" if t1 > t0 else f"at t = {t0:g}"
    off = ", off-axis" if c["principal_point"] else ""
    return (
        f"{c['name']}: {c['type']} {w}x{h}, fov {c['fov']:g} x {c['fov_y']:g} deg{off}, "
        f"{lens}, {shutter}, {_filter_text(c['pixel_filter'])}"
    )


def _count(n: int, what: str) -> str:
    return f"{n} {what}{'' if n == 1 else 's'}"


def _notes(notes: list[str]) -> list[str]:
    """What the importer said the objects came from."""
    return ["  as imported:", *(f"    {n}" for n in notes)] if notes else []


def _shapes_text(shapes: list[str], limit: int = 4) -> str:
    shown = ", ".join(shapes[:limit])
    return shown + (f" and {len(shapes) - limit} more" if len(shapes) > limit else "")


def format_summary(s: dict) -> str:
    """The text of ``mvpt inspect``."""
    lines = [f"scene: {s['scene']} ({s['source']})"]
    lines.append(f"cameras ({len(s['cameras'])}):")
    lines += [f"  {_camera_text(c)}" for c in s["cameras"]] or ["  none"]
    lines.append(f"lights ({len(s['lights'])}):")
    for light in s["lights"]:
        named = f" {light['id']!r}" if light["id"] else ""
        on = f" on shape {_name(light['shape'])}" if "shape" in light else ""
        lines.append(f"  {light['type']}{named}{on}")
    lines += _notes(s["light_notes"])
    if not s["lights"] and not s["light_notes"]:
        lines.append("  none")
    t = s["shapes"]
    lines.append(
        f"materials ({len(s['materials'])}; {_count(t['shapes'], 'shape')}, "
        f"{_count(t['triangles'], 'triangle')}"
        + (f", {t['analytic']} analytic" if t["analytic"] else "")
        + "):"
    )
    for m in s["materials"]:
        tris = f", {_count(m['triangles'], 'triangle')}" if m["triangles"] else ""
        named = f" {m['id']!r}" if m["id"] else ""
        lines.append(
            f"  {m['type']}{named}: {_count(len(m['shapes']), 'shape')}{tris} "
            f"({_shapes_text(m['shapes'])})"
        )
    lines += _notes(s["material_notes"])
    a = s["animation"]
    if a["names"]:
        lines.append("animations: " + ", ".join(a["names"]))
    if a["tracks"] or a["camera"]:
        lines.append(f"animation ({_count(len(a['tracks']), 'track')}):")
        lines += [f"  {tr['kind']} {_name(tr['id'])}: {tr['keys']} keys" for tr in a["tracks"]]
        if a["camera"]:
            lines.append(f"  camera: {a['camera']['keys']} keys")
    else:
        lines.append("animation: none (static)")
    if a["time_range"] is not None:
        lines.append(f"time range: [{a['time_range'][0]:g}, {a['time_range'][1]:g}]")
    lines.append(f"fallbacks ({len(s['fallbacks'])}):")
    lines += [f"  {f}" for f in s["fallbacks"]] or ["  none"]
    return "\n".join(lines)
