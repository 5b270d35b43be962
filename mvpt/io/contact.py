"""Contact sheet: every view tiled into one labelled sRGB PNG."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from mvpt.io.png import to_srgb8

LABEL_H = 14  # pixels reserved above each view for its name
PAD = 4  # gap between cells and around the sheet


def contact_sheet(
    views: list[tuple[str, np.ndarray]],
    path: str | Path,
    columns: int | None = None,
    label: bool = True,
) -> Path:
    """Tile linear (name, HxWx3) views in a grid of equal cells sized to the largest view.

    ``columns`` defaults to ceil(sqrt(n)).  Returns the path of the written PNG.
    """
    if not views:
        raise ValueError("contact_sheet needs at least one view")
    images = [(name, to_srgb8(img)) for name, img in views]
    n = len(images)
    cols = max(1, min(columns or math.ceil(math.sqrt(n)), n))
    rows = math.ceil(n / cols)
    label_h = LABEL_H if label else 0
    cell_w = max(img.shape[1] for _, img in images)
    cell_h = max(img.shape[0] for _, img in images) + label_h
    sheet = Image.new(
        "RGB", (PAD + cols * (cell_w + PAD), PAD + rows * (cell_h + PAD)), (32, 32, 32)
    )
    draw = ImageDraw.Draw(sheet)
    for i, (name, img) in enumerate(images):
        x = PAD + (i % cols) * (cell_w + PAD)
        y = PAD + (i // cols) * (cell_h + PAD)
        sheet.paste(Image.fromarray(img), (x, y + label_h))
        if label:
            draw.text((x + 1, y + 1), str(name), fill=(230, 230, 230))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(path)
    return path
