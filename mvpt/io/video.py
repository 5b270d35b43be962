"""MP4 (H.264) movies of linear frames, through imageio's FFMPEG plugin (imageio-ffmpeg)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mvpt.errors import MvptError
from mvpt.io.png import to_srgb8


def write_mp4(
    path: str | Path, frames: list[np.ndarray], fps: float, exposure: float = 0.0
) -> Path:
    """Write linear HxWx3 frames as an sRGB H.264 MP4 at ``fps``; returns the path.

    H.264 with 4:2:0 chroma needs even sizes: an odd width or height is padded
    by one row/column repeating the edge pixels.
    """
    import imageio

    if not frames:
        raise MvptError("no frames to write", source=str(path))
    if not fps > 0:
        raise MvptError(f"fps must be > 0, got {fps}", source=str(path))
    images = [to_srgb8(f, exposure) for f in frames]
    shape = images[0].shape
    for i, im in enumerate(images):
        if im.shape != shape:
            raise MvptError(
                f"frame {i} is {im.shape[1]}x{im.shape[0]}, frame 0 is "
                f"{shape[1]}x{shape[0]}; all frames need one size",
                source=str(path),
            )
    h, w = shape[:2]
    pad = ((0, h % 2), (0, w % 2), (0, 0))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = imageio.get_writer(
        path,
        format="FFMPEG",
        mode="I",
        fps=fps,
        codec="libx264",
        pixelformat="yuv420p",
        quality=8,
        macro_block_size=1,  # sizes are already even; do not let imageio resize
        ffmpeg_log_level="error",
    )
    try:
        for im in images:
            writer.append_data(np.pad(im, pad, mode="edge"))
    finally:
        writer.close()
    return path
