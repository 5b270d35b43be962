"""Looking Glass quilts: every view tiled into one sRGB PNG.

A quilt holds the views of a light-field display in ``cols x rows`` tiles,
view 0 (the leftmost camera) in the bottom-left tile, then left to right and
upwards, the last view top right.  The file name tells Looking Glass tools the
layout and the aspect of one view (its width / height):
``NAME_qs{cols}x{rows}a{aspect}.png``, e.g. ``scene_qs8x6a0.75.png``.

Layout rule (:func:`quilt_layout`): 45 views are 5x9 and 48 views 8x6 (the
Looking Glass 16"/32" and Portrait quilts, whatever the view aspect); any
other count is the exact factorisation ``cols x rows = N`` whose quilt image is
closest to square (``|log(cols W / (rows H))|`` least; ties to more columns).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from mvpt.errors import MvptError
from mvpt.io.png import write_png

#: View counts of the Looking Glass devices' standard quilts -> (cols, rows).
LOOKING_GLASS_LAYOUTS = {45: (5, 9), 48: (8, 6)}


def quilt_layout(count: int, aspect: float) -> tuple[int, int]:
    """(cols, rows) of a quilt of ``count`` views of ``aspect`` = width / height."""
    if count < 1:
        raise MvptError("a quilt needs at least one view", key="export")
    if count in LOOKING_GLASS_LAYOUTS:
        return LOOKING_GLASS_LAYOUTS[count]
    best = None
    for cols in range(count, 0, -1):  # more columns first: they win ties
        if count % cols:
            continue
        rows = count // cols
        score = abs(math.log(cols * aspect / rows))
        if best is None or score < best[0] - 1e-12:
            best = (score, cols, rows)
    return best[1], best[2]


def aspect_text(aspect: float) -> str:
    """The aspect as quilt names write it: at most 4 decimals, at least one (1.0, 0.75)."""
    text = f"{aspect:.4f}".rstrip("0")
    return text + "0" if text.endswith(".") else text


def quilt_name(stem: str, cols: int, rows: int, aspect: float) -> str:
    return f"{stem}_qs{cols}x{rows}a{aspect_text(aspect)}.png"


def assemble_quilt(views: list[np.ndarray], cols: int, rows: int) -> np.ndarray:
    """The (rows H, cols W, 3) quilt of equally sized views: view i in column
    i mod cols of the (i div cols)-th row counted from the bottom."""
    h, w = views[0].shape[:2]
    quilt = np.zeros((rows * h, cols * w, 3), dtype=np.float32)
    for i, view in enumerate(views):
        col, row_up = i % cols, i // cols
        top = (rows - 1 - row_up) * h
        quilt[top : top + h, col * w : (col + 1) * w] = view[..., :3]
    return quilt


def write_quilt(folder: str | Path, stem: str, views: list[np.ndarray]) -> Path:
    """Write the quilt of linear HxWx3 ``views`` (in view order, leftmost camera
    first) as ``folder/STEM_qs{cols}x{rows}a{aspect}.png``; returns the path."""
    if not views:
        raise MvptError("a quilt needs at least one view", key="export")
    shape = views[0].shape[:2]
    for i, v in enumerate(views):
        if v.shape[:2] != shape:
            raise MvptError(
                f"view {i} is {v.shape[1]}x{v.shape[0]}, view 0 {shape[1]}x{shape[0]}: a quilt"
                " needs views of one size (give --resolution)",
                key="export",
            )
    h, w = shape
    cols, rows = quilt_layout(len(views), w / h)
    path = Path(folder) / quilt_name(stem, cols, rows, w / h)
    return write_png(path, assemble_quilt(views, cols, rows))
