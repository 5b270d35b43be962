"""AOVs as EXR channels, and the RGBA image of a view.

A view's AOVs (mvpt.integrators.aovs: {channel: array}) become these extra
channels of ``views/NAME.exr``, ``layer.channel`` as Nuke and Blender group
them:

==========  =====================================================
depth       ``depth.Z`` (along the optical axis), ``depth.ray`` (along the ray)
normal      ``normal.X``, ``normal.Y``, ``normal.Z`` (camera space, OpenGL axes)
albedo      ``albedo.R``, ``albedo.G``, ``albedo.B``
alpha       ``alpha.A`` (coverage); with ``rgba`` it is the image's ``A``
==========  =====================================================

``rgba``: the image made RGBA with a transparent background.  The render's
colour holds the environment seen directly where camera rays miss; the AOV
pass measures that part ("background") in every pixel, and

    C_rgba = max(C - background, 0)  (0 where alpha = 0),   A = alpha

is the colour of the surfaces alone, premultiplied by their coverage, as
Blender's transparent film renders it.  (The expectation of C - background
is exactly that; in the pixels at a silhouette the two estimates' noise
does not cancel, and the clamp keeps it from going negative.)
"""

from __future__ import annotations

import numpy as np

#: (EXR channel, AOV array, component or None) per AOV name, in channel order.
LAYERS = {
    "depth": (("depth.Z", "depth", None), ("depth.ray", "distance", None)),
    "normal": tuple((f"normal.{c}", "normal", i) for i, c in enumerate("XYZ")),
    "albedo": tuple((f"albedo.{c}", "albedo", i) for i, c in enumerate("RGB")),
    "alpha": (("alpha.A", "alpha", None),),
}


def exr_channels(aovs: dict[str, np.ndarray] | None, rgba: bool = False) -> dict[str, np.ndarray]:
    """The extra EXR channels of one view's AOVs (alpha left out with ``rgba``: it is A)."""
    out: dict[str, np.ndarray] = {}
    for name, layer in LAYERS.items():
        source = layer[0][1]
        if not aovs or source not in aovs or (rgba and name == "alpha"):
            continue
        for channel, array, i in layer:
            out[channel] = aovs[array] if i is None else aovs[array][..., i]
    return out


def rgba_image(image: np.ndarray, aovs: dict[str, np.ndarray]) -> np.ndarray:
    """(H, W, 4) float32: the view's colour with the environment seen directly
    taken out, premultiplied by the first hit's coverage, and that coverage as A."""
    alpha = aovs["alpha"].astype(np.float32)
    colour = np.maximum(image - aovs["background"], 0.0)
    colour[alpha <= 0] = 0.0
    return np.dstack([colour, alpha]).astype(np.float32)
