"""Denoising with Intel Open Image Denoise (the ``pyoidn`` binding).

Each view is denoised on its own with OIDN's ``RT`` filter in HDR mode, from
its linear colour and, where given, the first-hit feature images (albedo in
[0, 1] and normals in [-1, 1]) of :mod:`mvpt.aovs`.  Those are pixel averages of
first hits, free of path noise, so they are passed as clean (``cleanAux``):
OIDN then keeps their edges instead of prefiltering them.

Frames of a sequence are denoised one at a time: OIDN 2 has no temporal mode
(no previous-frame or motion-vector input).

The images reach this module as host (NumPy) arrays on every backend, so OIDN
runs on its CPU device; a missing binding or a CPU it does not support is one
line (:func:`unavailable`), and the caller writes the noisy outputs anyway.
"""

from __future__ import annotations

import numpy as np

#: OIDN's filter quality (``high``: the best network, the one Blender's final renders use).
QUALITY = "high"


def unavailable() -> str | None:
    """Why denoising cannot run here (one line), or None if it can."""
    try:
        import pyoidn
    except ImportError as exc:  # the package or its bundled library
        return f"Open Image Denoise is not available ({exc}); install it with `pip install pyoidn`"
    try:
        if not pyoidn.Device.is_cpu_available():
            return "Open Image Denoise does not support this CPU (it needs SSE4.1 or NEON)"
    except Exception as exc:  # a library that loads but fails to create a device
        return f"Open Image Denoise could not start: {exc}"
    return None


def denoise(
    color: np.ndarray,
    albedo: np.ndarray | None = None,
    normal: np.ndarray | None = None,
    emitter: np.ndarray | None = None,
) -> np.ndarray:
    """One view, (H, W, 3) linear HDR colour -> (H, W, 3) denoised.

    A normal image is used only with an albedo image (OIDN's rule).  Negative
    or non-finite colour values (none in an unbiased render of positive
    emitters) are clamped to 0, which OIDN's HDR mode requires.

    ``emitter`` (H, W): the share of each pixel's first hits that see emission
    (a light's surface, the environment).  What a pixel sees of a light
    directly has no path noise, and OIDN alters such very bright pixels by
    10-20 % (on the Cornell box's light they held 95 % of the denoised image's
    squared error), so every pixel that sees some keeps its noisy value (at
    the light's edges that beats the blend by the share, whose denoised part
    is the one OIDN gets wrong: MSE 1.3e-4 against 1.6e-4 on the box at 128x128)."""
    import pyoidn

    color = np.nan_to_num(np.asarray(color, dtype=np.float32), nan=0.0, posinf=0.0, neginf=0.0)
    color = np.ascontiguousarray(np.maximum(color, 0.0))
    features = {}
    if albedo is not None:
        features["albedo"] = np.ascontiguousarray(np.clip(albedo, 0.0, 1.0), dtype=np.float32)
        if normal is not None:
            features["normal"] = np.ascontiguousarray(np.clip(normal, -1.0, 1.0), dtype=np.float32)
    out = pyoidn.denoise(color, hdr=True, clean_aux=bool(features), quality=QUALITY, **features)
    if emitter is not None:
        out = np.where(np.asarray(emitter)[..., None] > 0.0, color, out)
    return out


def denoise_views(
    images: dict[str, np.ndarray], features: dict[str, dict[str, np.ndarray]] | None = None
) -> dict[str, np.ndarray]:
    """Every view of a render denoised on its own; ``features[name]`` holds
    that view's ``albedo``, ``normal`` and ``emitter`` images, if any."""
    features = features or {}
    out = {}
    for name, image in images.items():
        f = features.get(name, {})
        out[name] = denoise(image, f.get("albedo"), f.get("normal"), f.get("emitter"))
    return out
