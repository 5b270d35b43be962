"""glTF materials as Mitsuba BSDFs and area emitters.

The metallic-roughness model maps to Mitsuba's ``principled`` BSDF (its
``base_color``, ``metallic`` and ``roughness``; Mitsuba's default ``specular``
0.5 is glTF's dielectric F0 = 0.04, i.e. an IOR of 1.5).  Textures become
``bitmap`` textures holding the texels times their factors, already linear
(base and emissive colour decoded from sRGB, spec 3.9.2), so that every factor
and texture multiply exactly as glTF says; the metallic-roughness texture's
blue channel is metallic, its green roughness (spec 3.9.2).  Around the
BSDF, outermost first: ``mask`` (alpha modes), ``normalmap`` (normal textures,
glTF's scale baked in: n = normalize((2 t - 1) (s, s, 1)), spec 3.9.3),
``twosided`` (double-sided, non-transmissive).  ``KHR_materials_transmission``
with ``KHR_materials_ior`` is a smooth ``dielectric`` (roughness 0) or a
``roughdielectric`` (GGX alpha = roughness^2) tinted by the base colour where
the transmission is whole and the material is not metallic, else the
principled BSDF's ``spec_trans``.  Emission (``emissiveFactor`` x texture x
``KHR_materials_emissive_strength``) is an ``area`` emitter's radiance, unit
for unit.  What does not map is said once (:class:`Fallbacks`).

glTF's UV origin is the image's top-left corner and v grows downward; so does
Mitsuba's (a bitmap's first row is at v = 0), so UVs pass unchanged and
``KHR_texture_transform`` is the bitmap's ``to_uv`` (:func:`uv_transform`).
"""

from __future__ import annotations

import io
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .gltf_data import GltfFile
from .importing import Fallbacks, bitmap, srgb_to_linear

if TYPE_CHECKING:  # pragma: no cover
    import mitsuba as mi

#: Material extensions mapped here; any other one on a material is said once.
MATERIAL_EXTENSIONS = (
    "KHR_materials_emissive_strength",
    "KHR_materials_transmission",
    "KHR_materials_ior",
)
#: Sampler wrap modes (spec 5.26) -> Mitsuba bitmap wrap_mode.
WRAP_MODES = {10497: "repeat", 33648: "mirror", 33071: "clamp"}
NEAREST_FILTERS = (9728, 9984, 9986)  # NEAREST, NEAREST_MIPMAP_NEAREST, NEAREST_MIPMAP_LINEAR


def uv_transform(offset, rotation: float, scale) -> np.ndarray:
    """KHR_texture_transform's 3x3 matrix T(offset) R(rotation) S(scale), row-major,
    for UVs with a top-left origin: R = [[cos, sin], [-sin, cos]], the rotation
    that turns the image clockwise on screen (the extension's README)."""
    c, s = math.cos(rotation), math.sin(rotation)
    t = np.array([[1, 0, offset[0]], [0, 1, offset[1]], [0, 0, 1]], dtype=np.float64)
    r = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]], dtype=np.float64)
    return t @ r @ np.diag([scale[0], scale[1], 1.0])


@dataclass
class MappedMaterial:
    """A glTF material in Mitsuba: the BSDF (shared by its meshes) and, if it
    glows, the radiance of the area emitter each of its meshes gets."""

    bsdf: Any  # mi.BSDF
    radiance: Any | None  # mi.Texture or an {"type": "rgb"} dict; None: no emission
    name: str
    #: One line on the mapping, for summaries ("principled, base colour texture").
    summary: str


class Materials:
    """The materials of one glTF file, mapped on first use (None: glTF's default)."""

    def __init__(self, gltf: GltfFile, fallbacks: Fallbacks):
        self.gltf = gltf
        self.fallbacks = fallbacks
        self._mapped: dict[int | None, MappedMaterial] = {}
        self._images: dict[int, np.ndarray] = {}

    def get(self, index: int | None, where: str) -> MappedMaterial:
        if index not in self._mapped:
            mat = {} if index is None else self.gltf.item("materials", index, where)
            self._mapped[index] = self._map(mat, index)
        return self._mapped[index]

    def all(self) -> list[MappedMaterial]:
        return list(self._mapped.values())

    # -- textures ---------------------------------------------------------

    def _image(self, index: int, where: str) -> np.ndarray:
        """Image ``index`` decoded: (H, W, 4) float32 in [0, 1], still encoded."""
        if index not in self._images:
            from PIL import Image

            img = self.gltf.item("images", index, where)
            what = f"images[{index}]"
            if "bufferView" in img:
                data = self.gltf.view_bytes(img["bufferView"], what)
            elif "uri" in img:
                data = self.gltf.uri_bytes(img["uri"], what)
            else:
                raise self.gltf.error(f"{what} has neither a uri nor a bufferView")
            try:
                pil = Image.open(io.BytesIO(data))
                pil.load()
            except Exception as e:  # PIL raises many kinds for a bad image
                raise self.gltf.error(f"{what} is not an image PIL can read: {e}") from None
            if pil.mode in ("I;16", "I;16B", "I"):
                arr = np.asarray(pil, dtype=np.float32) / 65535.0
                arr = np.stack([arr, arr, arr, np.ones_like(arr)], axis=-1)
            else:
                arr = np.asarray(pil.convert("RGBA"), dtype=np.float32) / 255.0
            self._images[index] = arr
        return self._images[index]

    def _texture(
        self,
        info: dict | None,
        where: str,
        texels: Callable[[np.ndarray], np.ndarray],
        nearest: bool = False,
    ) -> Any | None:
        """A Mitsuba bitmap of ``texels(image)`` (H, W, C linear values) for a glTF
        textureInfo, with its sampler's filter and wrap mode and its transform."""
        if not info:
            return None
        tex = self.gltf.item("textures", info.get("index"), where)
        ext = tex.get("extensions", {})
        source = tex.get("source")
        if source is None:
            names = ", ".join(ext) or "none"
            self.fallbacks.add(f"texture without a PNG/JPEG source ({names}) ignored", where)
            return None
        sampler = {}
        if "sampler" in tex:
            sampler = self.gltf.item("samplers", tex["sampler"], where)
        wrap_s, wrap_t = sampler.get("wrapS", 10497), sampler.get("wrapT", 10497)
        if wrap_s != wrap_t:
            self.fallbacks.add("different wrap modes in s and t: the s mode used for both", where)
        nearest = nearest or sampler.get("magFilter") in NEAREST_FILTERS
        transform = (info.get("extensions") or {}).get("KHR_texture_transform")
        uv_set = info.get("texCoord", 0)
        matrix = np.eye(3)
        if transform is not None:
            uv_set = transform.get("texCoord", uv_set)
            matrix = uv_transform(
                transform.get("offset", (0.0, 0.0)),
                float(transform.get("rotation", 0.0)),
                transform.get("scale", (1.0, 1.0)),
            )
        if uv_set != 0:
            self.fallbacks.add(f"texture on UV set {uv_set}: UV set 0 used instead", where)
        data = texels(self._image(source, where))
        return bitmap(data, WRAP_MODES.get(wrap_s, "repeat"), nearest, matrix)

    # -- the material -----------------------------------------------------

    def _map(self, mat: dict, index: int | None) -> MappedMaterial:
        import mitsuba as mi

        name = mat.get("name") or ("default" if index is None else f"material{index}")
        where = "the default material" if index is None else f"material '{name}'"
        pbr = mat.get("pbrMetallicRoughness", {})
        ext = mat.get("extensions", {})
        for e in ext:
            if e not in MATERIAL_EXTENSIONS:
                self.fallbacks.add(f"material extension {e} not supported: ignored", where)
        if mat.get("occlusionTexture"):
            self.fallbacks.add("occlusionTexture ignored (the path tracer finds occlusion)", where)

        base = np.asarray(pbr.get("baseColorFactor", (1.0, 1.0, 1.0, 1.0)), dtype=np.float32)
        metallic = float(pbr.get("metallicFactor", 1.0))
        roughness = float(pbr.get("roughnessFactor", 1.0))
        transmission = float(ext.get("KHR_materials_transmission", {}).get("transmissionFactor", 0))
        if ext.get("KHR_materials_transmission", {}).get("transmissionTexture"):
            self.fallbacks.add("transmissionTexture ignored: its factor used", where)
        ior = ext.get("KHR_materials_ior", {}).get("ior")
        base_info, mr_info = pbr.get("baseColorTexture"), pbr.get("metallicRoughnessTexture")
        parts = []

        base_color = _or_rgb(
            self._texture(base_info, where, lambda im: srgb_to_linear(im[..., :3]) * base[:3]),
            base[:3],
        )
        parts += ["base colour texture"] if base_info else []
        metal_tex = self._texture(mr_info, where, lambda im: im[..., 2:3] * metallic)
        rough_tex = self._texture(mr_info, where, lambda im: im[..., 1:2] * roughness)
        parts += ["metallic-roughness texture"] if mr_info else []

        if transmission >= 1.0 and metallic == 0.0 and metal_tex is None:
            eta = 1.5 if ior is None else float(ior)
            bsdf: dict[str, Any] = {
                "type": "dielectric",
                "int_ior": eta,
                "ext_ior": 1.0,
                "specular_transmittance": base_color,
            }
            if rough_tex is not None or roughness > 0.0:
                alpha = self._texture(mr_info, where, lambda im: (im[..., 1:2] * roughness) ** 2)
                bsdf |= {"type": "roughdielectric", "distribution": "ggx"}
                bsdf["alpha"] = alpha if alpha is not None else roughness**2
            kind = bsdf["type"]
            transmissive = True
        else:
            bsdf = {
                "type": "principled",
                "base_color": base_color,
                "metallic": metal_tex if metal_tex is not None else metallic,
                "roughness": rough_tex if rough_tex is not None else roughness,
            }
            if ior is not None:
                bsdf["eta"] = max(float(ior), 1.0 + 1e-4)  # ior 1: no reflection at all
            transmissive = transmission > 0.0
            if transmissive:
                bsdf["spec_trans"] = min(transmission, 1.0)
            kind = "principled"

        normal_info = mat.get("normalTexture")
        if normal_info:
            scale = float(normal_info.get("scale", 1.0))
            normal = self._texture(normal_info, where, lambda im: _scaled_normals(im, scale))
            if normal is not None:
                bsdf = {"type": "normalmap", "normalmap": normal, "bsdf": bsdf}
                parts.append("normal map")
        if mat.get("doubleSided", False) and not transmissive:
            bsdf = {"type": "twosided", "bsdf": bsdf}
            parts.append("two-sided")

        mode = mat.get("alphaMode", "OPAQUE")
        alpha = float(base[3])
        if mode in ("MASK", "BLEND"):
            cutoff = float(mat.get("alphaCutoff", 0.5))

            def coverage(a):
                return (a >= cutoff).astype(np.float32) if mode == "MASK" else a

            opacity = self._texture(
                base_info, where, lambda im: coverage(im[..., 3:4] * alpha), nearest=mode == "MASK"
            )
            if opacity is None:
                opacity = float(coverage(np.float32(alpha)))
            if not (isinstance(opacity, float) and opacity >= 1.0):
                bsdf = {"type": "mask", "opacity": opacity, "bsdf": bsdf}
                parts.append(f"alpha {mode.lower()}")
            if mode == "BLEND":
                self.fallbacks.add(
                    "alpha blending rendered as stochastic opacity (Mitsuba's mask)", where
                )

        strength = float(ext.get("KHR_materials_emissive_strength", {}).get("emissiveStrength", 1))
        emissive = np.asarray(mat.get("emissiveFactor", (0.0, 0.0, 0.0)), dtype=np.float32)
        emissive = emissive * np.float32(strength)
        radiance = None
        if np.any(emissive > 0):
            radiance = _or_rgb(
                self._texture(
                    mat.get("emissiveTexture"),
                    where,
                    lambda im: srgb_to_linear(im[..., :3]) * emissive,
                ),
                emissive,
            )
            parts.append("emissive")
            if mode != "OPAQUE":
                self.fallbacks.add("emission ignores the alpha mask", where)
        summary = ", ".join([kind] + parts)
        return MappedMaterial(mi.load_dict(bsdf), radiance, name, summary)


def _scaled_normals(image: np.ndarray, scale: float) -> np.ndarray:
    """Tangent-space normals re-encoded in [0, 1] with glTF's normal scale applied."""
    n = image[..., :3] * 2.0 - 1.0
    if scale != 1.0:
        n = n * np.array([scale, scale, 1.0], dtype=np.float32)
        n = n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-8)
    return (n + 1.0) * 0.5


def _or_rgb(texture, value) -> Any:
    """``texture``, or where there is none a constant colour."""
    return texture if texture is not None else {"type": "rgb", "value": [float(v) for v in value]}


def emitter(material: MappedMaterial) -> mi.Emitter | None:
    """A new area emitter (one per mesh) with the material's radiance; None if it does not glow."""
    import mitsuba as mi

    if material.radiance is None:
        return None
    return mi.load_dict({"type": "area", "radiance": material.radiance})
