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
"""

from __future__ import annotations

import numpy as np

REL_EPS = 1e-2
NOISE_FLOOR = 0.1
LUMA = np.array([0.2126, 0.7152, 0.0722])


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
    }


def overall(per_view: dict[str, dict], pixels: dict[str, int]) -> dict:
    """Pixel-weighted mean of the per-view errors (RMSE is the root of the mean MSE)."""
    total = sum(pixels.values())
    out = {}
    for k in ("mse", "relmse", "mse_raw", "mse_ref_var"):
        out[k] = sum(per_view[n][k] * pixels[n] for n in per_view) / total
    out["rmse"] = float(np.sqrt(out["mse"]))
    out["reference_noise_limited"] = any(v["reference_noise_limited"] for v in per_view.values())
    return out


def speedup(base: dict, base_s: float, errors: dict, seconds: float) -> dict:
    """Time-to-equal-quality speed-ups over ``base`` (errors with ``mse`` and ``relmse``):
    ``speedup`` from MSE x time, ``speedup_relmse`` from relative MSE x time, and the
    plain ``mse_ratio``."""

    def ratio(a: float, b: float) -> float:
        return a / b if b > 0 else float("inf")

    return {
        "speedup": ratio(base["mse"] * base_s, errors["mse"] * seconds),
        "speedup_relmse": ratio(base["relmse"] * base_s, errors["relmse"] * seconds),
        "mse_ratio": ratio(base["mse"], errors["mse"]),
    }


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
