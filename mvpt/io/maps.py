"""Adaptive renders' maps: native samples per pixel (PNG, colour scale) and the error (EXR)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mvpt.io.exr import write_exr


def write_adaptive_maps(folder: str | Path, maps: dict) -> list[Path]:
    """Per view: NAME-samples.png (native samples per pixel, colour scale) and
    NAME-error.exr (the relative error estimate that drove the map)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name, counts in maps["samples"].items():
        h, w = counts.shape
        fig, ax = plt.subplots(figsize=(4.5, 4.5 * h / w + 0.3), dpi=100)
        im = ax.imshow(counts, cmap="viridis", interpolation="nearest")
        ax.set_title(f"{name}: native samples per pixel", fontsize=9)
        ax.axis("off")
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
        path = folder / f"{name}-samples.png"
        fig.savefig(path, bbox_inches="tight")
        plt.close(fig)
        err = folder / f"{name}-error.exr"
        write_exr(err, maps["error"][name].astype(np.float32))
        written += [path, err]
    return written
