"""UsdShade materials as Mitsuba BSDFs: UsdPreviewSurface -> ``principled``.

=======================  ===================================================
UsdPreviewSurface input  Mitsuba
=======================  ===================================================
diffuseColor             ``base_color``
metallic, roughness      ``metallic``, ``roughness`` (principled squares it)
ior                      ``eta`` (F0 = ((ior - 1) / (ior + 1))^2; ior <= 1: 1.01)
clearcoat,               ``clearcoat``, ``clearcoat_gloss`` = (0.1 - a) / 0.099
clearcoatRoughness       with a = clamp(r^2, 0.001, 0.1) (principled's lerp)
useSpecularWorkflow = 1  metallic 0, ``specular`` = mean(specularColor) / 0.08
                         (F0 = 0.08 specular; the colour's hue is dropped)
emissiveColor            an ``area`` emitter on the mesh (front side)
opacity < 1              opacityThreshold > 0: ``mask`` of opacity >= threshold;
                         ``presence``: ``mask`` of opacity; ``transparent``
                         (diffuse reduced, the rest transmitted): ``spec_trans``
                         = 1 - opacity
normal (a texture)       ``normalmap`` (tangent space from the st derivatives)
occlusion, displacement  ignored (said where authored)
=======================  ===================================================

Inputs connected to a ``UsdUVTexture`` become bitmaps (:mod:`.textures`); to a
``UsdPrimvarReader_float3`` (colours) the mesh's primvar as a vertex colour.
A mesh's ``doubleSided`` wraps its BSDF in ``twosided`` (Mitsuba's BSDFs are
black from behind).  No material bound: ``diffuse`` of ``displayColor`` (0.18
grey without one), as Hydra's fallback surface; a material whose surface is
not a UsdPreviewSurface (MaterialX, a renderer's own network) gets the same
fallback, said once with the material's path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .textures import Texture, Textures, connected_source, shader_input

#: The grey of USD's fallback surface (UsdPreviewSurface's diffuseColor default).
GREY = 0.18


@dataclass
class Surface:
    """What a mesh gets from its material."""

    bsdf: object  # mi.BSDF, shared by the meshes of one material
    emission: object | None = None  # the area emitter's radiance (texture or dict)
    primvar: str | None = None  # the st primvar its textures read
    color_primvar: str | None = None  # the primvar it reads as vertex_color


class Materials:
    """Surfaces by (material, sidedness, display colour), each built once."""

    def __init__(self, source: str, fallbacks, textures: Textures):
        self.source = source
        self.fallbacks = fallbacks
        self.textures = textures
        self._cache: dict[tuple, Surface] = {}

    def surface(self, material, double_sided: bool, display) -> Surface:
        """The Surface of a UsdShade.Material (or None: unbound); ``display``: the
        mesh's constant displayColor, "varying" (a per-vertex primvar) or None."""
        key = (str(material.GetPath()) if material else None, double_sided, display)
        if key not in self._cache:
            self._cache[key] = self._build(material, double_sided, display)
        return self._cache[key]

    def _build(self, material, double_sided: bool, display) -> Surface:
        import mitsuba as mi

        if material is None:
            return self._fallback(double_sided, display)
        shader = _preview_surface(material)
        if shader is None:
            outputs = [o.GetFullName() for o in material.GetSurfaceOutputs()]
            ids = sorted({_terminal_id(material, o) for o in material.GetSurfaceOutputs()} - {""})
            what = ", ".join(ids) or ", ".join(outputs) or "no surface output"
            self.fallbacks.add(
                material.GetPath(),
                f"shader network not mapped ({what}): diffuse displayColor or {GREY} grey",
            )
            return self._fallback(double_sided, display)
        self._st: list[str] = []
        self._color: str | None = None
        self._node = shader
        path = shader.GetPath()

        bsdf: dict = {"type": "principled", "base_color": self._param("diffuseColor", GREY, 3)}
        bsdf["roughness"] = self._param("roughness", 0.5, 1)
        if int(shader_input(shader, "useSpecularWorkflow", 0)):
            spec = shader_input(shader, "specularColor", (0.0, 0.0, 0.0))
            if connected_source(shader, "specularColor"):
                self.fallbacks.add(path, "a textured specularColor is not mapped: specular 0.5")
                bsdf["specular"] = 0.5
            else:
                bsdf["specular"] = float(np.clip(np.mean(spec) / 0.08, 0.0, 1.0))
                if max(spec) - min(spec) > 1e-6:
                    self.fallbacks.add(path, "specularColor's hue dropped (its mean is used)")
            bsdf["metallic"] = 0.0
        else:
            bsdf["metallic"] = self._param("metallic", 0.0, 1)
            ior = float(shader_input(shader, "ior", 1.5))
            if ior <= 1.0:
                self.fallbacks.add(path, f"ior {ior} <= 1 is rendered as 1.01")
                ior = 1.01
            bsdf["eta"] = ior
        clearcoat = self._param("clearcoat", 0.0, 1)
        if not _is_zero(clearcoat):
            bsdf["clearcoat"] = clearcoat
            bsdf["clearcoat_gloss"] = self._param(
                "clearcoatRoughness", 0.01, 1, f=_clearcoat_gloss, tag="gloss"
            )

        threshold = float(shader_input(shader, "opacityThreshold", 0.0))
        mode = str(shader_input(shader, "opacityMode", "transparent"))
        opacity = self._param("opacity", 1.0, 1)
        mask = None
        transmissive = False
        if not _is_one(opacity):
            if threshold > 0.0:
                mask = self._param(
                    "opacity", 1.0, 1, f=lambda v: (v >= threshold).astype(v.dtype), tag="cut"
                )
            elif mode == "presence":
                mask = opacity
            else:
                bsdf["spec_trans"] = self._param("opacity", 1.0, 1, f=lambda v: 1.0 - v, tag="1-")
                transmissive = True

        normal = connected_source(shader, "normal")
        if normal is not None and normal[0].GetShaderId() == "UsdUVTexture":
            tex = self.textures.texture(
                normal[0], normal[1], 3, f=lambda v: 0.5 * (v + 1.0), tag="n"
            )
            if isinstance(tex, Texture):
                self._st.append(tex.primvar)
                bsdf = {"type": "normalmap", "normalmap": tex.texture, "bsdf": bsdf}
        elif normal is not None:
            self.fallbacks.add(path, f"normal from {normal[0].GetShaderId()!r} not mapped: ignored")
        for name in ("displacement", "occlusion"):
            inp = shader.GetInput(name)
            if inp and (inp.HasConnectedSource() or inp.GetAttr().HasAuthoredValue()):
                self.fallbacks.add(path, f"{name} is not mapped: ignored")

        if double_sided and not transmissive:
            bsdf = {"type": "twosided", "bsdf": bsdf}
        if mask is not None:
            bsdf = {"type": "mask", "opacity": mask, "bsdf": bsdf}
        emission = self._param("emissiveColor", 0.0, 3)
        if _is_zero(emission):
            emission = None
        if len(set(self._st)) > 1:
            self.fallbacks.add(
                material.GetPath(),
                f"textures read st primvars {sorted(set(self._st))}: {self._st[0]!r} for all",
            )
        return Surface(
            bsdf=mi.load_dict(bsdf),
            emission=emission,
            primvar=self._st[0] if self._st else None,
            color_primvar=self._color,
        )

    def _param(self, name: str, default, components: int, f=None, tag: str = ""):
        """An input of the current UsdPreviewSurface as a Mitsuba value: a float, an
        rgb dict, a texture object or a vertex-colour attribute."""
        node = self._node
        src = connected_source(node, name)
        if src is not None:
            source, output = src
            sid = source.GetShaderId()
            if sid == "UsdUVTexture":
                tex = self.textures.texture(source, output, components, f, tag)
                if isinstance(tex, Texture):
                    self._st.append(tex.primvar)
                    return tex.texture
                return _value(tex, components)
            if sid.startswith("UsdPrimvarReader") and components == 3 and f is None:
                self._color = str(shader_input(source, "varname", "displayColor"))
                return {"type": "mesh_attribute", "name": "vertex_color"}
            self.fallbacks.add(
                source.GetPath(), f"{sid!r} feeding {name} is not mapped: its value used"
            )
        value = np.asarray(shader_input(node, name, default), dtype=np.float64)
        return _value(f(value) if f else value, components)

    def _fallback(self, double_sided: bool, display) -> Surface:
        import mitsuba as mi

        color_primvar = None
        if display == "varying":
            reflectance = {"type": "mesh_attribute", "name": "vertex_color"}
            color_primvar = "displayColor"
        else:
            rgb = display if display is not None else (GREY, GREY, GREY)
            reflectance = {"type": "rgb", "value": [float(c) for c in rgb]}
        bsdf = {"type": "diffuse", "reflectance": reflectance}
        if double_sided:
            bsdf = {"type": "twosided", "bsdf": bsdf}
        return Surface(bsdf=mi.load_dict(bsdf), color_primvar=color_primvar)


def _preview_surface(material):
    """The UsdPreviewSurface shader of a material's universal surface, or None."""
    shader, _, _ = material.ComputeSurfaceSource()
    if shader and shader.GetShaderId() == "UsdPreviewSurface":
        return shader
    return None


def _terminal_id(material, output) -> str:
    """The shader id behind a material's surface output (``""`` if none)."""
    for attr in output.GetValueProducingAttributes(shaderOutputsOnly=True):
        from pxr import UsdShade

        return str(UsdShade.Shader(attr.GetPrim()).GetShaderId() or "")
    return ""


def _value(v, components: int):
    """A constant as a Mitsuba value: a float, or an rgb dict."""
    v = np.asarray(v, dtype=np.float64).ravel()
    if components == 1:
        return float(v[0])
    v = np.broadcast_to(v, (3,)) if v.size == 1 else v[:3]
    return {"type": "rgb", "value": [float(c) for c in v]}


def _is_zero(v) -> bool:
    if isinstance(v, float):
        return v == 0.0
    if isinstance(v, dict) and v.get("type") == "rgb":
        return not any(v["value"])
    return False


def _is_one(v) -> bool:
    return isinstance(v, float) and v >= 1.0


def _clearcoat_gloss(r):
    """principled's clearcoat alpha is lerp(0.1, 0.001, gloss); USD's alpha is r^2."""
    alpha = np.clip(np.asarray(r, dtype=np.float64) ** 2, 0.001, 0.1)
    return (0.1 - alpha) / 0.099
