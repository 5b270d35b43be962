"""sRGB 8-bit previews of linear images (RGBA: straight alpha, as PNG stores it)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image


def to_srgb8(rgb: np.ndarray, exposure: float = 0.0) -> np.ndarray:
    """Linear RGB (scaled by 2**exposure) -> sRGB uint8 HxWx3; NaN -> 0, +inf -> 255."""
    a = np.asarray(rgb, dtype=np.float32)
    if a.ndim == 2:
        a = np.repeat(a[:, :, None], 3, axis=2)
    a = np.nan_to_num(a * np.float32(2.0**exposure), nan=0.0, posinf=1.0, neginf=0.0)
    a = np.clip(a, 0.0, 1.0)
    srgb = np.where(a <= 0.0031308, 12.92 * a, 1.055 * np.power(a, 1.0 / 2.4) - 0.055)
    return np.clip(np.round(srgb * 255.0), 0, 255).astype(np.uint8)


def to_srgba8(rgba: np.ndarray, exposure: float = 0.0) -> np.ndarray:
    """Premultiplied linear RGBA -> straight-alpha sRGB uint8 HxWx4 (colour / alpha
    where alpha > 0, 0 where it is 0)."""
    a = np.asarray(rgba, dtype=np.float32)
    alpha = np.clip(np.nan_to_num(a[..., 3]), 0.0, 1.0)
    inv = np.divide(1.0, alpha, out=np.zeros_like(alpha), where=alpha > 0)
    colour = to_srgb8(a[..., :3] * inv[..., None], exposure)
    return np.dstack([colour, np.round(alpha * 255.0).astype(np.uint8)])


def write_png(path: str | Path, rgb: np.ndarray, exposure: float = 0.0) -> Path:
    """Write a linear HxWx3 image as an sRGB 8-bit PNG (HxWx4: premultiplied RGBA,
    written with straight alpha); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rgb = np.asarray(rgb)
    rgba = rgb.ndim == 3 and rgb.shape[2] == 4
    Image.fromarray(to_srgba8(rgb, exposure) if rgba else to_srgb8(rgb, exposure)).save(path)
    return path
