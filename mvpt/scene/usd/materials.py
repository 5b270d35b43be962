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
        #: What each material became, one line each (summaries: mvpt inspect).
        self.summary: dict[str, str] = {}

    def surface(self, material, double_sided: bool, display) -> Surface:
        """The Surface of a UsdShade.Material (or None: unbound); ``display``: the
        mesh's constant displayColor, "varying" (a per-vertex primvar) or None."""
        shader = _preview_surface(material) if material else None
        if shader is None:
            if material:
                self._say_unmapped(material)
            key = (None, double_sided, display)
        else:
            key = (str(material.GetPath()), double_sided)
        if key not in self._cache:
            if shader is None:
                self._cache[key] = self._fallback(double_sided, display)
            else:
                self._cache[key] = self._preview(material, shader, double_sided)
        return self._cache[key]

    def _say_unmapped(self, material) -> None:
        outputs = [o.GetFullName() for o in material.GetSurfaceOutputs()]
        ids = sorted({_terminal_id(o) for o in material.GetSurfaceOutputs()} - {""})
        what = ", ".join(ids) or ", ".join(outputs) or "no surface output"
        self.summary[str(material.GetPath())] = f"{what}: not mapped, diffuse"
        self.fallbacks.add(
            f"shader network not mapped ({what}): diffuse displayColor or {GREY} grey",
            material.GetPath(),
        )

    def _preview(self, material, shader, double_sided: bool) -> Surface:
        """A UsdPreviewSurface as principled (the module's table)."""
        import mitsuba as mi

        path = shader.GetPath()
        param = _Inputs(shader, self.textures, self.fallbacks)
        bsdf: dict = {"type": "principled", "base_color": param("diffuseColor", GREY, 3)}
        bsdf["roughness"] = param("roughness", 0.5, 1)
        if int(shader_input(shader, "useSpecularWorkflow", 0)):
            spec = shader_input(shader, "specularColor", (0.0, 0.0, 0.0))
            if connected_source(shader, "specularColor"):
                self.fallbacks.add("a textured specularColor is not mapped: specular 0.5", path)
                bsdf["specular"] = 0.5
            else:
                bsdf["specular"] = float(np.clip(np.mean(spec) / 0.08, 0.0, 1.0))
                if max(spec) - min(spec) > 1e-6:
                    self.fallbacks.add("specularColor's hue dropped (its mean is used)", path)
            bsdf["metallic"] = 0.0
        else:
            bsdf["metallic"] = param("metallic", 0.0, 1)
            ior = float(shader_input(shader, "ior", 1.5))
            if ior <= 1.0:
                self.fallbacks.add(f"ior {ior} <= 1 is rendered as 1.01", path)
                ior = 1.01
            bsdf["eta"] = ior
        clearcoat = param("clearcoat", 0.0, 1)
        if not _is_zero(clearcoat):
            bsdf["clearcoat"] = clearcoat
            bsdf["clearcoat_gloss"] = param(
                "clearcoatRoughness", 0.01, 1, _clearcoat_gloss, "gloss"
            )

        threshold = float(shader_input(shader, "opacityThreshold", 0.0))
        mode = str(shader_input(shader, "opacityMode", "transparent"))
        opacity = param("opacity", 1.0, 1)
        mask = None
        transmissive = False
        if not _is_one(opacity):
            if threshold > 0.0:
                mask = param("opacity", 1.0, 1, lambda v: (v >= threshold).astype(v.dtype), "cut")
            elif mode == "presence":
                mask = opacity
            else:
                bsdf["spec_trans"] = param("opacity", 1.0, 1, lambda v: 1.0 - v, "1-")
                transmissive = True

        normal = connected_source(shader, "normal")
        normal_mapped = False
        if normal is not None and normal[0].GetShaderId() == "UsdUVTexture":
            # Mitsuba's normalmap reads n = 2 v - 1; USD's input is n itself.
            tex = self.textures.texture(normal[0], normal[1], 3, lambda v: 0.5 * (v + 1.0), "n")
            if isinstance(tex, Texture):
                param.st.append(tex.primvar)
                bsdf = {"type": "normalmap", "normalmap": tex.texture, "bsdf": bsdf}
                normal_mapped = True
        elif normal is not None:
            self.fallbacks.add(f"normal from {normal[0].GetShaderId()!r} not mapped: ignored", path)
        for name in ("displacement", "occlusion"):
            inp = shader.GetInput(name)
            if inp and (inp.HasConnectedSource() or inp.GetAttr().HasAuthoredValue()):
                self.fallbacks.add(f"{name} is not mapped: ignored", path)

        if double_sided and not transmissive:
            bsdf = {"type": "twosided", "bsdf": bsdf}
        if mask is not None:
            bsdf = {"type": "mask", "opacity": mask, "bsdf": bsdf}
        emission = param("emissiveColor", 0.0, 3)
        notes = [f"{name} textured" for name in param.textured]
        notes += ["normal map"] if normal_mapped else []
        notes += ["emissive"] if not _is_zero(emission) else []
        notes += ["cut-out" if threshold > 0 else "presence mask"] if mask is not None else []
        notes += ["transmissive"] if transmissive else []
        self.summary[str(material.GetPath())] = ", ".join(["principled", *notes])
        if len(set(param.st)) > 1:
            self.fallbacks.add(
                f"textures read st primvars {sorted(set(param.st))}: {param.st[0]!r} for all",
                material.GetPath(),
            )
        return Surface(
            bsdf=mi.load_dict(bsdf),
            emission=None if _is_zero(emission) else emission,
            primvar=param.st[0] if param.st else None,
            color_primvar=param.color,
        )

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


class _Inputs:
    """The inputs of one UsdPreviewSurface as Mitsuba values (a float, an rgb dict,
    a texture object, a vertex-colour attribute); the st primvars its textures read."""

    def __init__(self, shader, textures: Textures, fallbacks):
        self.shader = shader
        self.textures = textures
        self.fallbacks = fallbacks
        self.st: list[str] = []
        self.color: str | None = None
        self.textured: list[str] = []  # the inputs read from textures

    def __call__(self, name: str, default, components: int, f=None, tag: str = ""):
        """Input ``name`` as ``components`` values, mapped by ``f`` (``tag`` names it)."""
        src = connected_source(self.shader, name)
        if src is not None:
            source, output = src
            sid = source.GetShaderId()
            if sid == "UsdUVTexture":
                tex = self.textures.texture(source, output, components, f, tag)
                if isinstance(tex, Texture):
                    self.st.append(tex.primvar)
                    if name not in self.textured:
                        self.textured.append(name)
                    return tex.texture
                return _value(tex, components)
            if sid.startswith("UsdPrimvarReader") and components == 3 and f is None:
                self.color = str(shader_input(source, "varname", "displayColor"))
                return {"type": "mesh_attribute", "name": "vertex_color"}
            self.fallbacks.add(
                f"{sid!r} feeding {name} is not mapped: its value used", source.GetPath()
            )
        value = np.asarray(shader_input(self.shader, name, default), dtype=np.float64)
        return _value(f(value) if f else value, components)


def _preview_surface(material):
    """The UsdPreviewSurface shader of a material's universal surface, or None."""
    shader, _, _ = material.ComputeSurfaceSource()
    if shader and shader.GetShaderId() == "UsdPreviewSurface":
        return shader
    return None


def _terminal_id(output) -> str:
    """The shader id behind a material's surface output (``""`` if none)."""
    from pxr import UsdShade

    for attr in output.GetValueProducingAttributes(shaderOutputsOnly=True):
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
