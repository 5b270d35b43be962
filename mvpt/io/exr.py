"""Linear images as OpenEXR files (ZIP-compressed scanline, float32).

Channels: R, G, B, and A for RGBA images (colour premultiplied by alpha, the
EXR convention), plus any named extra channels ("depth.Z", "normal.X", ...:
``layer.channel``, as Nuke and Blender group them; mvpt.io.aovs names them).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenEXR


def _as_image(rgb: np.ndarray) -> np.ndarray:
    a = np.asarray(rgb, dtype=np.float32)
    if a.ndim == 2:
        a = np.repeat(a[:, :, None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise ValueError(f"expected an HxWx3 or HxWx4 image, got shape {a.shape}")
    return np.ascontiguousarray(a)


def write_exr(
    path: str | Path, rgb: np.ndarray, channels: dict[str, np.ndarray] | None = None
) -> Path:
    """Write a linear HxWx3 image (HxWx4: RGBA, premultiplied) as float32 EXR,
    with the extra (H, W) ``channels`` by name; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    image = _as_image(rgb)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    planes = {"RGBA" if image.shape[2] == 4 else "RGB": image}
    for name, plane in (channels or {}).items():
        plane = np.ascontiguousarray(plane, dtype=np.float32)
        if plane.shape != image.shape[:2]:
            raise ValueError(f"channel {name}: shape {plane.shape}, image {image.shape[:2]}")
        planes[name] = plane
    with OpenEXR.File(header, planes) as f:
        f.write(str(path))
    return path


def read_exr_channels(path: str | Path) -> dict[str, np.ndarray]:
    """Every channel of an EXR by name, each an (H, W) float32 array."""
    with OpenEXR.File(str(path), separate_channels=True) as f:
        return {name: np.asarray(c.pixels, dtype=np.float32) for name, c in f.channels().items()}


def read_exr(path: str | Path) -> np.ndarray:
    """Read an EXR's R, G, B channels as an HxWx3 float32 array (Y is broadcast to grey)."""
    ch = read_exr_channels(path)
    if all(k in ch for k in "RGB"):
        planes = [ch["R"], ch["G"], ch["B"]]
    elif "Y" in ch:
        planes = [ch["Y"]] * 3
    else:
        raise ValueError(f"{path}: no R, G, B (or Y) channels, found {sorted(ch)}")
    return np.stack(planes, axis=-1)
