"""UsdLux lights as Mitsuba emitters.

Every light's scalar emission is L = intensity 2^exposure color (times
``UsdLux.BlackbodyTemperatureAsRgb(colorTemperature)`` where enabled), in
mvpt's radiance units (USD: 1 nit renders as pixel value 1).  ``normalize``
divides it by the light's world-space area (UsdLuxLightAPI's sizeFactor).

============  =============================================================
UsdLux        Mitsuba
============  =============================================================
RectLight     ``rectangle`` (width x height, emitting along its -Z) with an
              ``area`` emitter of radiance L; its texture is not mapped (said)
DiskLight     ``disk`` (radius, emitting along -Z), ``area``
SphereLight   ``sphere``, ``area``; treatAsPoint: ``point`` of the sphere's
              intensity L pi r^2 (normalized: L / 4)
CylinderLight ``cylinder`` along X without caps, ``area``
DistantLight  ``directional`` along its -Z, irradiance E = L (normalize, or
              angle 0) or L pi sin^2(angle / 2) (UsdLux's sizeFactor); the
              angle's soft shadows are not rendered (said)
DomeLight     ``envmap`` of its latlong texture times L (Mitsuba's envmap is
              OpenEXR's latlong: +Y the pole, u = 1/2 along +Z, 1/4 along +X),
              turned by the light's rotation; DomeLight_1 with its pole on Z
              (poleAxis Z, or scene on a Z-up stage) turned by R_x(90 deg)
              first; no texture: ``constant`` L
============  =============================================================

Area lights are scene geometry (black, opaque from behind) and hold their
rest pose.  One environment only: a second dome light is said and left out.
"""

from __future__ import annotations

import math

import numpy as np

from ..importing import envmap_emitter
from .textures import read_image

#: The black BSDF of the shapes that carry area lights.
_BLACK = {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.0, 0.0, 0.0]}}
#: Turns a map with its pole on +Y into one with its pole on +Z (R_x(+90 deg)).
POLE_Z = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])

LIGHT_TYPES = (
    "RectLight",
    "DiskLight",
    "SphereLight",
    "CylinderLight",
    "DistantLight",
    "DomeLight",
    "DomeLight_1",
)
#: The light types that are the environment.
DOME_TYPES = ("DomeLight", "DomeLight_1")


def emission(prim, code) -> np.ndarray:
    """L = intensity 2^exposure color (blackbody tint where enabled), RGB."""
    from pxr import Usd, UsdLux

    t = Usd.TimeCode(code)
    api = UsdLux.LightAPI(prim)
    scalar = float(api.GetIntensityAttr().Get(t)) * 2.0 ** float(api.GetExposureAttr().Get(t))
    rgb = np.asarray(api.GetColorAttr().Get(t), dtype=np.float64)
    if api.GetEnableColorTemperatureAttr().Get(t):
        temp = float(api.GetColorTemperatureAttr().Get(t))
        rgb = rgb * np.asarray(UsdLux.BlackbodyTemperatureAsRgb(temp), dtype=np.float64)
    return scalar * rgb


def light(prim, world: np.ndarray, code: float, up_axis: str, fallbacks) -> dict | None:
    """The scene-dict entry of a UsdLux light prim (of :data:`DOME_TYPES`: the
    environment emitter); None: not mapped."""
    from pxr import Usd, UsdLux

    t = Usd.TimeCode(code)
    path = prim.GetPath()
    kind = prim.GetTypeName()
    api = UsdLux.LightAPI(prim)
    radiance = emission(prim, code)
    normalize = bool(api.GetNormalizeAttr().Get(t))
    _said_refinements(prim, api, t, fallbacks)

    def area_light(shape: dict, area: float) -> dict:
        value = radiance / area if normalize and area > 0 else radiance
        return shape | {"bsdf": _BLACK, "emitter": {"type": "area", "radiance": _rgb(value)}}

    if kind == "RectLight":
        rect = UsdLux.RectLight(prim)
        w, h = float(rect.GetWidthAttr().Get(t)), float(rect.GetHeightAttr().Get(t))
        if rect.GetTextureFileAttr().Get(t) and rect.GetTextureFileAttr().Get(t).path:
            fallbacks.add("the rect light's texture is not mapped: uniform emission", path)
        m = world @ np.diag([0.5 * w, 0.5 * h, 1.0, 1.0]) @ _flip()
        return area_light({"type": "rectangle", "to_world": _transform(m)}, _area(m) * 4.0)
    if kind == "DiskLight":
        r = float(UsdLux.DiskLight(prim).GetRadiusAttr().Get(t))
        m = world @ np.diag([r, r, 1.0, 1.0]) @ _flip()
        return area_light({"type": "disk", "to_world": _transform(m)}, _area(m) * math.pi)
    if kind == "SphereLight":
        sphere = UsdLux.SphereLight(prim)
        r = float(sphere.GetRadiusAttr().Get(t))
        s = _uniform_scale(world, path, fallbacks)
        centre = world[:3, 3]
        if sphere.GetTreatAsPointAttr().Get(t):
            # A sphere of radiance L has intensity L pi r^2 in every direction.
            value = radiance / 4.0 if normalize else radiance * math.pi * (r * s) ** 2
            return {
                "type": "point",
                "position": _vec(centre),
                "intensity": _rgb(value),
            }
        shape = {"type": "sphere", "center": _vec(centre), "radius": r * s}
        return area_light(shape, 4.0 * math.pi * (r * s) ** 2)
    if kind == "CylinderLight":
        cyl = UsdLux.CylinderLight(prim)
        length, r = float(cyl.GetLengthAttr().Get(t)), float(cyl.GetRadiusAttr().Get(t))
        if cyl.GetTreatAsLineAttr().Get(t):
            fallbacks.add("treatAsLine is not mapped: rendered as the cylinder", path)
        shape = {
            "type": "cylinder",
            "p0": [-0.5 * length, 0.0, 0.0],
            "p1": [0.5 * length, 0.0, 0.0],
            "radius": r,
            "to_world": _transform(world),
        }
        sx = np.linalg.norm(world[:3, 0])
        syz = 0.5 * (np.linalg.norm(world[:3, 1]) + np.linalg.norm(world[:3, 2]))
        return area_light(shape, 2.0 * math.pi * r * syz * length * sx)
    if kind == "DistantLight":
        angle = float(UsdLux.DistantLight(prim).GetAngleAttr().Get(t))
        theta = min(max(math.radians(angle) / 2.0, 0.0), math.pi)
        if theta > 0.0:
            fallbacks.add(
                f"angle {angle:g} deg is not mapped: a directional light (hard shadows)", path
            )
        size = 1.0
        if theta > 0.0 and not normalize:  # UsdLux's sizeFactor: E = L pi sin^2(theta)
            s2 = math.sin(theta) ** 2
            size = math.pi * s2 if theta <= math.pi / 2 else math.pi * (2.0 - s2)
        direction = world[:3, :3] @ np.array([0.0, 0.0, -1.0])
        direction /= np.linalg.norm(direction)
        return {
            "type": "directional",
            "direction": _vec(direction),
            "irradiance": _rgb(radiance * size),
        }
    if kind in DOME_TYPES:
        return dome(prim, world, code, up_axis, radiance, fallbacks)
    return None


def describe(prim, entry: dict) -> str:
    """One line on what a light became (summaries: mvpt inspect)."""
    kind = entry["type"]
    if "emitter" in entry:
        what = f"{kind} area light, radiance {_short(entry['emitter']['radiance']['value'])}"
    elif kind == "directional":
        what = (
            f"directional along {_short(entry['direction'])}, "
            f"irradiance {_short(entry['irradiance']['value'])}"
        )
    elif kind == "point":
        what = (
            f"point at {_short(entry['position'])}, intensity {_short(entry['intensity']['value'])}"
        )
    elif kind == "envmap":
        what = "latlong environment map"
    else:
        what = f"constant environment, radiance {_short(entry['radiance']['value'])}"
    return f"{prim.GetTypeName()} {prim.GetPath()}: {what}"


def _short(v) -> str:
    return "(" + ", ".join(f"{float(c):.4g}" for c in v) + ")"


def dome(prim, world, code, up_axis: str, radiance, fallbacks) -> dict:
    """The environment emitter of a DomeLight (see the module's table)."""
    import mitsuba as mi
    from pxr import Usd, UsdLux

    t = Usd.TimeCode(code)
    path = prim.GetPath()
    rotation = np.eye(4)
    rotation[:3, :3] = _rotation(world[:3, :3])
    if prim.GetTypeName() == "DomeLight_1":
        pole = str(UsdLux.DomeLight_1(prim).GetPoleAxisAttr().Get())
        if pole == "Z" or (pole == "scene" and up_axis == "Z"):
            rotation = rotation @ POLE_Z
    api = (
        UsdLux.DomeLight_1(prim) if prim.GetTypeName() == "DomeLight_1" else UsdLux.DomeLight(prim)
    )
    asset = api.GetTextureFileAttr().Get(t)
    if not asset or not asset.path:
        return {"type": "constant", "radiance": _rgb(radiance)}
    from ...errors import MvptError

    if not asset.resolvedPath:
        raise MvptError(
            f"the texture @{asset.path}@ of dome light <{path}> does not exist "
            "(relative paths resolve from the folder of the layer that names it)"
        )
    fmt = str(api.GetTextureFormatAttr().Get(t))
    image = _environment_image(asset.resolvedPath, path)
    if fmt not in ("automatic", "latlong"):
        fallbacks.add(f"texture format {fmt!r} is not mapped: a constant of the map's mean", path)
        return {"type": "constant", "radiance": _rgb(radiance * image.reshape(-1, 3).mean(0))}
    bitmap = mi.Bitmap(np.ascontiguousarray(image * radiance, dtype=np.float32))
    return {"type": "envmap", "bitmap": bitmap, "to_world": _transform(rotation)}


def envmap_file(filename: str | None, up_axis: str) -> dict | None:
    """The environment of ``--envmap FILE`` (:func:`mvpt.scene.importing.envmap_emitter`)
    with its pole turned onto the stage's up axis; None without one."""
    entry = envmap_emitter(filename)
    if entry is not None:
        entry["to_world"] = _transform(POLE_Z if up_axis == "Z" else np.eye(4))
    return entry


def _environment_image(resolved: str, path) -> np.ndarray:
    """(H, W, 3) linear RGB of an environment map (8-bit files: sRGB decoded)."""
    return read_image(resolved, f"{resolved} of <{path}>", "auto")[..., :3]


def _said_refinements(prim, api, t, fallbacks) -> None:
    """Say the light controls that are not mapped where they change anything."""
    from pxr import UsdLux

    path = prim.GetPath()
    for name, attr in (("diffuse", api.GetDiffuseAttr()), ("specular", api.GetSpecularAttr())):
        if float(attr.Get(t)) != 1.0:
            fallbacks.add(f"the {name} multiplier {float(attr.Get(t)):g} is not mapped: 1", path)
    if prim.HasAPI(UsdLux.ShapingAPI):
        shaping = UsdLux.ShapingAPI(prim)
        cone = shaping.GetShapingConeAngleAttr().Get(t)
        focus = shaping.GetShapingFocusAttr().Get(t)
        ies = shaping.GetShapingIesFileAttr().Get(t)
        if (cone is not None and cone < 90) or focus or (ies and ies.path):
            fallbacks.add("light shaping (cone, focus, IES) is not mapped: unshaped", path)
    if prim.HasAPI(UsdLux.ShadowAPI) and not UsdLux.ShadowAPI(prim).GetShadowEnableAttr().Get(t):
        fallbacks.add("shadow:enable = false is not mapped: it casts shadows", path)


def _flip() -> np.ndarray:
    """R_y(180 deg): Mitsuba's shapes face +Z, UsdLux's rect and disk lights emit along -Z."""
    return np.diag([-1.0, 1.0, -1.0, 1.0])


def _area(m: np.ndarray) -> float:
    """|m e_x x m e_y|: the area factor of the unit square under m."""
    return float(np.linalg.norm(np.cross(m[:3, 0], m[:3, 1])))


def _uniform_scale(world, path, fallbacks) -> float:
    s = np.linalg.norm(world[:3, :3], axis=0)
    if s.max() - s.min() > 1e-6 * s.max():
        fallbacks.add("a sphere light under a non-uniform scale: radius times the mean scale", path)
    return float(s.mean())


def _rotation(m3: np.ndarray) -> np.ndarray:
    """The rotation of a 3x3 matrix (polar decomposition: U V^T of its SVD)."""
    u, _, vt = np.linalg.svd(m3)
    r = u @ vt
    return r if np.linalg.det(r) > 0 else u @ np.diag([1.0, 1.0, -1.0]) @ vt


def _transform(m: np.ndarray):
    import mitsuba as mi

    return mi.ScalarTransform4f(np.asarray(m, dtype=np.float64).tolist())


def _rgb(v) -> dict:
    return {"type": "rgb", "value": [float(c) for c in np.broadcast_to(v, (3,))]}


def _vec(v) -> list[float]:
    return [float(c) for c in v[:3]]
