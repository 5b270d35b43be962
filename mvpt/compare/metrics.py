"""Errors against the reference, speed-ups, and the region with the largest error.

With a two-half reference ``ref = (h1 + h2) / 2``, ``mean((x - ref)^2)`` over-
estimates the true MSE of ``x`` by the reference's own variance, estimated per
pixel by ``(h1 - h2)^2 / 4``; it is subtracted (``*_ref_var`` keeps it).  The
corrected value is floored at :data:`NOISE_FLOOR` times the raw one (a noisy
reference then shows as ``reference_noise_limited``).  Relative MSE is
``mean((x - ref)^2 / (ref^2 + 1e-2))``, corrected the same way.

Speed-up of a method over Mitsuba's ``path``: with MSE ~ 1 / time, the time
Mitsuba needs to reach the method's error, over the method's time:
``(mse_path * seconds_path) / (mse_method * seconds_method)``; at equal time
this is the MSE ratio ``mse_path / mse_method`` (also reported).  Linear MSE is
dominated by the brightest pixels (the edges of lights seen directly), so the
same ratio of relative MSE x time is reported too (``speedup_relmse``).

Block MSE (:func:`block_errors`) is the MSE of 8 x 8 block means: white
per-pixel noise shrinks 64-fold there, error correlated over a block does not,
so it shows the low-frequency error that per-pixel MSE hides
(``speedup_block``, the same time-to-equal-quality ratio in block MSE).

Error shares by pixel class (:func:`pixel_classes`, :func:`error_sums`): which
pixels hold a method's squared error; lights seen directly, geometric edges,
surfaces the multi-view method does not share, or the rest.

Without a reference (:func:`seed_errors`): with R >= 2 renders of a method at
independent seeds, the per-pixel sample variance across them estimates, without
bias, the MSE of one render of an unbiased method (``seeds``).  It does not see a
bias, but neither does it carry the reference's noise, which a heavy-tailed
scene (a rare, very bright path) puts in every reference of the independent method
that is not many times longer than its fireflies' rate.

After denoising, the same errors of each method's denoised views against the
(not denoised) reference, and a structural metric, HDR-FLIP (NVIDIA's
perceptual error, :func:`flip`; 0 is identical), of the noisy and of the
denoised views.  A denoiser's output is no longer
~ 1 / time, so its MSE ratios are equal-time ratios, not times to equal quality.
"""

from __future__ import annotations

import numpy as np

REL_EPS = 1e-2
NOISE_FLOOR = 0.1
#: Side of the blocks of the block MSE, in pixels.
BLOCK = 8
#: Glossy lobes sharper than this alpha count as ``sharp`` pixels (as unshared paths do).
SHARP_ALPHA = 0.05
#: The pixel classes of the error shares; a pixel can be in several of the first three.
CLASSES = ("emitter", "edge", "sharp", "other")
#: Points per pixel side whose rays find the ``emitter`` and ``edge`` pixels:
#: (CLASS_SIDE + 1)^2 per pixel, its corners among them (a light less than a
#: pixel tall falls between the corners of a small film).
CLASS_SIDE = 2
#: Hit normals further apart than this (cosine) make an ``edge`` (Mitsuba merges
#: the shapes of one BSDF into one mesh, so a crease need not change the shape).
EDGE_COS = 0.866
LUMA = np.array([0.2126, 0.7152, 0.0722])
#: Black pixels between the views FLIP sees side by side (wider than its filters' support).
FLIP_GAP = 16


def _corrected(raw: float, var: float) -> tuple[float, bool]:
    floor = NOISE_FLOOR * raw
    return (raw - var, False) if raw - var > floor else (floor, True)


def view_errors(x: np.ndarray, ref: np.ndarray, halves: tuple | None = None) -> dict:
    """MSE, RMSE and relative MSE of one view (H, W, 3) against the reference."""
    x, ref = x.astype(np.float64), ref.astype(np.float64)
    err2 = (x - ref) ** 2
    denom = ref**2 + REL_EPS
    if halves is not None:
        var = (halves[0].astype(np.float64) - halves[1].astype(np.float64)) ** 2 / 4.0
    else:
        var = np.zeros_like(ref)
    mse_raw, var_mean = float(err2.mean()), float(var.mean())
    rel_raw, rel_var = float((err2 / denom).mean()), float((var / denom).mean())
    mse, limited = _corrected(mse_raw, var_mean)
    relmse, _ = _corrected(rel_raw, rel_var)
    return {
        "mse": mse,
        "rmse": float(np.sqrt(mse)),
        "relmse": relmse,
        "mse_raw": mse_raw,
        "mse_ref_var": var_mean,
        "relmse_raw": rel_raw,
        "relmse_ref_var": rel_var,
        "reference_noise_limited": limited,
        "mean_rel_diff": float(x.mean() / ref.mean() - 1.0) if ref.mean() else float("nan"),
        **block_errors(x, ref, halves),
    }


def flip(images: list[np.ndarray], refs: list[np.ndarray]) -> float:
    """Mean HDR-FLIP error over every pixel of the views (lists of (H, W, 3)).

    One FLIP evaluation of all views side by side (a call has a fixed cost of a
    tenth of a second; its exposure range is the whole scene's), gaps not
    counted."""
    import flip_evaluator

    def row(views: list[np.ndarray]) -> np.ndarray:
        h = max(v.shape[0] for v in views)
        gap = np.zeros((h, FLIP_GAP, 3), np.float32)
        parts = []
        for v in views:
            v = np.nan_to_num(np.maximum(v.astype(np.float32), 0.0), posinf=0.0)
            parts += [np.pad(v, ((0, h - v.shape[0]), (0, 0), (0, 0))), gap]
        return np.ascontiguousarray(np.concatenate(parts[:-1], axis=1))

    error_map, _, _ = flip_evaluator.evaluate(row(refs), row(images), "HDR", applyMagma=False)
    mask = row([np.ones_like(v) for v in refs])[..., 0] > 0
    return float(error_map[..., 0][mask].mean())


def block_means(img: np.ndarray, block: int = BLOCK) -> np.ndarray:
    """Means (h, w, C) of the complete block x block tiles of an (H, W, C) image.

    The incomplete tiles at the right and bottom borders are dropped, so that
    every mean averages block^2 pixels and all have the same noise."""
    h, w = img.shape[0] // block, img.shape[1] // block
    tiles = img[: h * block, : w * block].astype(np.float64)
    return tiles.reshape(h, block, w, block, img.shape[2]).mean(axis=(1, 3))


def block_errors(x: np.ndarray, ref: np.ndarray, halves: tuple | None = None) -> dict:
    """MSE of the 8 x 8 block means of one view against the reference's, corrected
    for the reference's noise as :func:`view_errors` does (None without a block)."""
    xb, rb = block_means(x), block_means(ref)
    blocks = xb.shape[0] * xb.shape[1]
    if blocks == 0:
        return {"block_mse": None, "block_mse_raw": None, "block_mse_ref_var": None, "blocks": 0}
    raw = float(((xb - rb) ** 2).mean())
    # ref = (h1 + h2) / 2 block-averaged is (H1 + H2) / 2, whose variance
    # (H1 - H2)^2 / 4 estimates without bias (the halves are independent).
    var = 0.0
    if halves is not None:
        var = float(((block_means(halves[0]) - block_means(halves[1])) ** 2).mean() / 4.0)
    mse, limited = _corrected(raw, var)
    return {
        "block_mse": mse,
        "block_mse_raw": raw,
        "block_mse_ref_var": var,
        "block_reference_noise_limited": limited,
        "blocks": blocks,
    }


def overall(per_view: dict[str, dict], pixels: dict[str, int]) -> dict:
    """Pixel-weighted mean of the per-view errors (RMSE is the root of the mean MSE);
    block MSE is the mean over every view's blocks."""
    total = sum(pixels.values())
    out = {}
    for k in ("mse", "relmse", "mse_raw", "mse_ref_var"):
        out[k] = sum(per_view[n][k] * pixels[n] for n in per_view) / total
    out["rmse"] = float(np.sqrt(out["mse"]))
    out["reference_noise_limited"] = any(v["reference_noise_limited"] for v in per_view.values())
    blocks = sum(v.get("blocks", 0) for v in per_view.values())
    for k in ("block_mse", "block_mse_raw", "block_mse_ref_var"):
        with_blocks = [v for v in per_view.values() if v.get("blocks")]
        out[k] = sum(v[k] * v["blocks"] for v in with_blocks) / blocks if blocks else None
    return out


def speedup(base: dict, base_s: float, errors: dict, seconds: float) -> dict:
    """Time-to-equal-quality speed-ups over ``base`` (errors with ``mse`` and ``relmse``):
    ``speedup`` from MSE x time, ``speedup_relmse`` from relative MSE x time, the
    plain ``mse_ratio``, and ``speedup_block`` from block MSE x time where both
    errors have ``block_mse`` (None where a view has no complete block)."""

    def ratio(a: float, b: float) -> float:
        return a / b if b > 0 else float("inf")

    out = {
        "speedup": ratio(base["mse"] * base_s, errors["mse"] * seconds),
        "speedup_relmse": ratio(base["relmse"] * base_s, errors["relmse"] * seconds),
        "mse_ratio": ratio(base["mse"], errors["mse"]),
    }
    if "block_mse" in base and "block_mse" in errors:
        known = base["block_mse"] is not None and errors["block_mse"] is not None
        out["speedup_block"] = (
            ratio(base["block_mse"] * base_s, errors["block_mse"] * seconds) if known else None
        )
    return out


def _point_hits(scene, cameras, side: int):
    """Per observer, in order: (shape id + 1 (0: miss), emitter flag) and the
    hit normal facing the camera, at its (side * H + 1, side * W + 1) points
    (lens centre, time 0)."""
    import drjit as dr
    import mitsuba as mi

    from ..integrators.emitter_cv import iter_corner_grids

    def value(si):
        valid = si.is_valid()
        lit = valid & (si.emitter(scene) != None)  # noqa: E711 (Dr.Jit pointer comparison)
        shape = mi.Float(dr.reinterpret_array(mi.UInt32, si.shape)) + 1.0
        n = dr.mulsign(si.n, dr.dot(si.n, si.to_world(si.wi)))
        return dr.select(valid, shape, 0.0), dr.select(lit, 1.0, 0.0), n.x, n.y, n.z

    for _, g in iter_corner_grids(scene, cameras, value, side):
        yield g[..., :2], g[..., 2:]


def _per_pixel(grid: np.ndarray, side: int) -> np.ndarray:
    """The (side + 1)^2 points of every pixel from a point grid (side * H + 1,
    side * W + 1, C): (H, W, C, (side + 1)^2)."""
    win = np.lib.stride_tricks.sliding_window_view(grid, (side + 1, side + 1), axis=(0, 1))
    win = win[::side, ::side]
    return win.reshape(*win.shape[:3], -1)


def _view_classes(hits: np.ndarray, normals: np.ndarray, side: int) -> dict[str, np.ndarray]:
    """``emitter`` and ``edge`` maps (H, W) of one view from its point hits."""
    h, n = _per_pixel(hits, side), _per_pixel(normals, side)
    shape = h[:, :, 0]
    other_shape = (shape.max(-1) != shape.min(-1)).astype(bool)
    # Same shape everywhere and hit: a crease where a normal turns from the first point's.
    cos = np.einsum("hwcp,hwc->hwp", n, n[..., 0])
    crease = (shape[..., 0] > 0) & (cos.min(-1) < EDGE_COS)
    return {"emitter": h[:, :, 1].max(-1) > 0, "edge": other_shape | crease}


def pixel_classes(
    scene, observers, alpha_limit: float = SHARP_ALPHA, side: int = CLASS_SIDE
) -> dict[str, dict[str, np.ndarray]]:
    """Per view, boolean (H, W) maps of the classes of the error shares, from rays
    through (side + 1)^2 points of each pixel (its corners among them; lens
    centre, time 0, as the emitter control variate traces them):

    * ``emitter``: a point sees a surface emitter directly (an environment
      seen where the rays miss is not one);
    * ``edge``: the points see different shapes, or some hit and some miss, or
      one shape whose normal turns by more than acos(EDGE_COS);
    * ``sharp``: a corner sees a surface the multi-view method does not share
      or glossy with alpha < ``alpha_limit``
      (:func:`~mvpt.integrators.unshared.unshared_pixels`, whatever the
      view's pixel filter);
    * ``other``: none of these.

    They depend on the scene and the observers alone: one set per comparison."""
    import warnings

    from ..camera import CameraArray
    from ..integrators.unshared import unshared_pixels
    from ..sharing.materials import MaterialTable

    cameras = CameraArray(observers)
    with warnings.catch_warnings():  # (the multi-view method warns of unknown BSDFs itself)
        warnings.simplefilter("ignore")
        materials = MaterialTable(scene)
    sharp = cameras.split_pixels(unshared_pixels(scene, cameras, materials, alpha_limit)[:, None])
    out = {}
    for o, hits in zip(observers, _point_hits(scene, cameras, side), strict=True):
        c = _view_classes(*hits, side)
        c["sharp"] = sharp[o.name][..., 0]
        c["other"] = ~(c["emitter"] | c["edge"] | c["sharp"])
        out[o.name] = c
    return out


def pixel_share(classes: dict[str, dict[str, np.ndarray]]) -> dict[str, float]:
    """Each class's fraction of all the views' pixels."""
    total = sum(c["other"].size for c in classes.values())
    return {k: sum(int(c[k].sum()) for c in classes.values()) / total for k in CLASSES}


def error_sums(x: np.ndarray, ref: np.ndarray, classes: dict[str, np.ndarray]) -> dict:
    """Squared error (x - ref)^2, channels summed, over the whole view (``total``)
    and over each class's pixels; not corrected for the reference's noise."""
    e = ((x.astype(np.float64) - ref.astype(np.float64)) ** 2).sum(-1)
    return {"total": float(e.sum()), **{k: float(e[m].sum()) for k, m in classes.items()}}


def error_share(sums: list[dict]) -> dict[str, float]:
    """Each class's share of the squared error summed over views (:func:`error_sums`);
    the classes overlap, so the shares can sum to more than 1."""
    total = sum(s["total"] for s in sums)
    return {k: sum(s[k] for s in sums) / total if total > 0 else 0.0 for k in CLASSES}


def mean_errors(evals: list[dict]) -> dict:
    """The errors of repeated renders averaged: every number of ``evals[0]`` (nested
    dicts included) is the mean over the repeats, a flag is true where any is.
    (The MSE of one render of a firefly-prone scene is itself heavy-tailed.)"""
    first = evals[0]
    out = {}
    for k, v in first.items():
        if isinstance(v, dict):
            out[k] = mean_errors([e[k] for e in evals])
        elif isinstance(v, bool):
            out[k] = any(e[k] for e in evals)
        elif isinstance(v, int | float) and all(e.get(k) is not None for e in evals):
            out[k] = float(np.mean([e[k] for e in evals]))
        else:
            out[k] = v
    return out


def seed_errors(images: list[dict[str, np.ndarray]], ref: dict[str, np.ndarray]) -> dict:
    """MSE and relative MSE of one render from R >= 2 renders at independent seeds
    (``images``: per render, view name -> (H, W, 3)): the mean over the pixels of every
    view of the sample variance across the renders (ddof 1; E[s^2] = Var = MSE for an
    unbiased estimator); the reference only normalises the relative MSE."""
    mse = rel = 0.0
    pixels = 0
    for name, r in ref.items():
        stack = np.stack([im[name] for im in images]).astype(np.float64)
        var = stack.var(axis=0, ddof=1)
        mse += float(var.sum())
        rel += float((var / (r.astype(np.float64) ** 2 + REL_EPS)).sum())
        pixels += var.size
    return {"mse": mse / pixels, "relmse": rel / pixels, "renders": len(images)}


def optional_text(v, spec: str = ".2f") -> str:
    """``v`` formatted by ``spec``, or "n/a" where there is none (None)."""
    return "n/a" if v is None else format(v, spec)


def share_text(share: dict | None, classes=CLASSES, unit: str = " %") -> str:
    """Shares of ``classes`` (default ``emitter / edge / sharp / other``) in per
    cent, followed by ``unit`` ("n/a": none)."""
    if not share:
        return "n/a"
    return " / ".join(f"{100 * share[k]:.0f}" for k in classes) + unit


def crop_size(width: int, height: int) -> int:
    """Side of the zoomed crop: a quarter of the shorter side, 4 to 64 pixels."""
    return int(max(1, min(width, height, max(4, min(64, min(width, height) // 4)))))


def worst_region(errors: list[np.ndarray], ref: np.ndarray, size: int) -> tuple[int, int]:
    """(x, y) of the top-left corner of the size x size window of the largest summed
    relative luminance squared error over ``errors`` (each H x W x 3, method - reference);
    relative, so that the edges of bright lights do not always win."""
    denom = (ref.astype(np.float64) @ LUMA) ** 2 + REL_EPS
    e = sum(((d.astype(np.float64) @ LUMA) ** 2 / denom for d in errors), np.zeros(denom.shape))
    e = np.nan_to_num(e, nan=0.0, posinf=1e30)
    s = np.pad(e.cumsum(0).cumsum(1), ((1, 0), (1, 0)))
    box = s[size:, size:] - s[:-size, size:] - s[size:, :-size] + s[:-size, :-size]
    y, x = np.unravel_index(int(np.argmax(box)), box.shape)
    return int(x), int(y)
