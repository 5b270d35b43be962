"""UsdUVTexture nodes as Mitsuba ``bitmap`` textures.

The image is decoded here (``mi.Bitmap``: PNG, JPEG, EXR, HDR, ...), so that
every part of the node maps exactly: 8- and 16-bit values to [0, 1], the
``sourceColorSpace`` (``sRGB``: the sRGB curve on r, g, b; ``raw``; ``auto``:
sRGB for 8-bit files, raw otherwise), the output's channel (``r``, ``g``,
``b``, ``a``, ``rgb``, with USD's rules for one- and two-channel files),
``value * scale + bias``, and any further per-input map (``f``).  The result
goes to Mitsuba as raw data, rows flipped: USD's st has t up, Mitsuba's v
runs down the image, so the mesh's texture coordinates stay USD's st.  A
``UsdTransform2d`` between the st reader and the texture is the bitmap's
``to_uv``.  Wrap modes: ``repeat``, ``mirror``, ``clamp`` as themselves,
``black`` as ``clamp`` (said), ``useMetadata`` as ``repeat``; Mitsuba has one
mode for both axes (wrapS, said where wrapT differs).
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...errors import MvptError
from ..importing import bitmap, srgb_to_linear

_WRAP = {"repeat": "repeat", "mirror": "mirror", "clamp": "clamp", "black": "clamp"}
_CHANNEL = {"r": 0, "g": 1, "b": 2, "a": 3}


@dataclass
class Texture:
    """A texture for one shader input: the Mitsuba object and the st primvar it reads."""

    texture: object  # mi.Texture
    primvar: str  # the mesh primvar of its texture coordinates


class Textures:
    """Decoded images and the textures made from them, each made once."""

    def __init__(self, source: str, fallbacks):
        self.source = source
        self.fallbacks = fallbacks
        self._images: dict[tuple[str, str], np.ndarray] = {}
        self._textures: dict[tuple, Texture] = {}

    def texture(
        self,
        node,
        output: str,
        components: int,
        f: Callable[[np.ndarray], np.ndarray] | None = None,
        tag: str = "",
    ) -> Texture | np.ndarray:
        """The texture of UsdUVTexture ``node`` (a UsdShade.Shader) at ``output``, as
        ``components`` channels (1 or 3), mapped by ``f`` (``tag`` names ``f`` in
        the cache); a constant (np.ndarray) where the node has no file."""
        path = str(node.GetPath())
        scale = np.asarray(shader_input(node, "scale", (1.0, 1.0, 1.0, 1.0)), dtype=np.float64)
        bias = np.asarray(shader_input(node, "bias", (0.0, 0.0, 0.0, 0.0)), dtype=np.float64)
        asset = shader_input(node, "file", None)
        channels = _channels(output, components)
        if asset is None or not asset.path:
            fallback = np.asarray(
                shader_input(node, "fallback", (0.0, 0.0, 0.0, 1.0)), dtype=np.float64
            )
            value = (fallback * scale + bias)[channels]
            return f(value) if f else value
        resolved = asset.resolvedPath
        if not resolved:
            raise MvptError(
                f"texture @{asset.path}@ of <{path}> does not exist (relative paths resolve "
                "from the folder of the layer that names it)",
                source=self.source,
            )
        space = str(shader_input(node, "sourceColorSpace", "auto"))
        wrap_s, wrap_t = (str(shader_input(node, k, "useMetadata")) for k in ("wrapS", "wrapT"))
        st_name, to_uv = self._coordinates(node)
        key = (resolved, space, output, components, tuple(scale), tuple(bias), tag, wrap_s)
        key += (st_name, None if to_uv is None else tuple(np.asarray(to_uv).ravel()))
        if key in self._textures:
            return self._textures[key]
        if wrap_s == "black" or wrap_t == "black":
            self.fallbacks.add("wrap mode 'black' is rendered as 'clamp'", path)
        if wrap_s != wrap_t:
            self.fallbacks.add(f"wrapT {wrap_t!r} differs from wrapS: {wrap_s!r} for both", path)
        image = self._image(resolved, space, path)  # (H, W, 4) linear, rows bottom-up
        data = (image * scale + bias)[..., channels]
        if f is not None:
            data = f(data)
        texture = Texture(bitmap(data, _WRAP.get(wrap_s, "repeat"), to_uv=to_uv), st_name)
        self._textures[key] = texture
        return texture

    def _coordinates(self, node) -> tuple[str, np.ndarray | None]:
        """The st primvar name of the node (through a UsdTransform2d: its 3x3 matrix)."""
        src = connected_source(node, "st")
        to_uv = None
        if src is not None and src[0].GetShaderId() == "UsdTransform2d":
            t2d = src[0]
            s = np.asarray(shader_input(t2d, "scale", (1.0, 1.0)), dtype=np.float64)
            r = math.radians(float(shader_input(t2d, "rotation", 0.0)))
            t = np.asarray(shader_input(t2d, "translation", (0.0, 0.0)), dtype=np.float64)
            # st' = R(r) S st + t (UsdTransform2d: scale, then rotate, then translate).
            c, si = math.cos(r), math.sin(r)
            to_uv = np.array(
                [[c * s[0], -si * s[1], t[0]], [si * s[0], c * s[1], t[1]], [0.0, 0.0, 1.0]]
            )
            src = connected_source(t2d, "in")
        if src is None:
            self.fallbacks.add("st is not connected: primvar 'st' used", node.GetPath())
            return "st", to_uv
        reader = src[0]
        if not reader.GetShaderId().startswith("UsdPrimvarReader"):
            self.fallbacks.add(
                f"{reader.GetShaderId()!r} as st is not mapped: primvar 'st'", reader.GetPath()
            )
            return "st", to_uv
        return str(shader_input(reader, "varname", "st")), to_uv

    def _image(self, resolved: str, space: str, node_path: str) -> np.ndarray:
        """(H, W, 4) float64, linear where asked, alpha 1 where absent, rows bottom-up."""
        key = (resolved, space)
        if key not in self._images:
            what = f"texture {resolved} of <{node_path}>"
            self._images[key] = read_image(resolved, what, space, self.source)[::-1]
        return self._images[key]


def _channels(output: str, components: int) -> list[int]:
    """Channel indices of (r, g, b, a) for a node output read as ``components`` values."""
    if output in _CHANNEL:
        return [_CHANNEL[output]] * components
    return [0, 1, 2] if components == 3 else [0]


def read_image(resolved: str, what: str, space: str, source: str | None = None) -> np.ndarray:
    """(H, W, 4) float64 of an image file (a packaged asset too), rows as stored:
    8- and 16-bit values to [0, 1]; the sRGB curve undone on r, g, b for ``space``
    ``sRGB``, and for ``auto`` in 8-bit files; one channel: r = g = b = it, a = 1;
    two: r = g = b = the first, a = the second.  ``what`` names it in the error
    line of a file Mitsuba cannot read."""
    import mitsuba as mi

    local = local_file(resolved)
    try:
        raw = np.array(mi.Bitmap(local))
    except RuntimeError as exc:
        why = " ".join(str(exc).split())
        raise MvptError(f"cannot read {what}: {why}", source=source) from None
    finally:
        if local != resolved:
            Path(local).unlink(missing_ok=True)
    raw = raw.reshape(raw.shape[0], raw.shape[1], -1)
    eight_bit = raw.dtype == np.uint8
    if np.issubdtype(raw.dtype, np.integer):
        raw = raw / float(np.iinfo(raw.dtype).max)
    raw = raw.astype(np.float64)
    n = raw.shape[2]
    rgb = raw[..., :3] if n >= 3 else np.repeat(raw[..., :1], 3, axis=2)
    alpha = raw[..., 3:4] if n >= 4 else (raw[..., 1:2] if n == 2 else np.ones_like(raw[..., :1]))
    if space == "sRGB" or (space == "auto" and eight_bit):
        rgb = srgb_to_linear(rgb)
    return np.concatenate([rgb, alpha], axis=2)


def local_file(resolved: str) -> str:
    """A file Mitsuba can open: the resolved path, or a copy of a packaged (usdz) asset."""
    if "[" not in resolved and Path(resolved).is_file():
        return resolved
    from pxr import Ar

    asset = Ar.GetResolver().OpenAsset(Ar.ResolvedPath(resolved))
    if asset is None:
        return resolved
    suffix = Path(resolved.rstrip("]").split("[")[-1]).suffix
    with tempfile.NamedTemporaryFile(suffix=suffix, delete=False) as tmp:
        tmp.write(bytes(asset.GetBuffer()))
    return tmp.name


def shader_input(shader, name: str, default):
    """The value of a shader input (following connections to interface inputs)."""
    inp = shader.GetInput(name)
    if not inp:
        return default
    for attr in inp.GetValueProducingAttributes():
        value = attr.Get()
        if value is not None:
            return value
    return default


def connected_source(shader, name: str):
    """(source shader, output name) connected to input ``name``, or None."""
    from pxr import UsdShade

    inp = shader.GetInput(name)
    if not inp:
        return None
    for attr in inp.GetValueProducingAttributes(shaderOutputsOnly=True):
        base, _ = UsdShade.Utils.GetBaseNameAndType(attr.GetName())
        return UsdShade.Shader(attr.GetPrim()), str(base)
    return None
