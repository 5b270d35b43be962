"""sRGB 8-bit previews of linear images."""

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


def write_png(path: str | Path, rgb: np.ndarray, exposure: float = 0.0) -> Path:
    """Write a linear HxWx3 image as an sRGB 8-bit PNG; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(to_srgb8(rgb, exposure)).save(path)
    return path
