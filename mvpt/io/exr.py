"""Linear RGB float32 images as OpenEXR files (ZIP-compressed scanline, R/G/B channels)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenEXR


def _as_rgb(rgb: np.ndarray) -> np.ndarray:
    a = np.asarray(rgb, dtype=np.float32)
    if a.ndim == 2:
        a = np.repeat(a[:, :, None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"expected an HxWx3 image, got shape {a.shape}")
    return np.ascontiguousarray(a)


def write_exr(path: str | Path, rgb: np.ndarray) -> Path:
    """Write a linear HxWx3 image as float32 EXR (channels R, G, B); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {"RGB": _as_rgb(rgb)}) as f:
        f.write(str(path))
    return path


def read_exr(path: str | Path) -> np.ndarray:
    """Read an EXR's R, G, B channels as an HxWx3 float32 array (Y is broadcast to grey)."""
    with OpenEXR.File(str(path), separate_channels=True) as f:
        ch = {name: c.pixels for name, c in f.channels().items()}
    if all(k in ch for k in "RGB"):
        planes = [ch["R"], ch["G"], ch["B"]]
    elif "Y" in ch:
        planes = [ch["Y"]] * 3
    else:
        raise ValueError(f"{path}: no R, G, B (or Y) channels, found {sorted(ch)}")
    return np.stack([np.asarray(p, dtype=np.float32) for p in planes], axis=-1)
