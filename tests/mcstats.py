"""Statistics for Monte Carlo tests: compare estimators through independent runs.

Each estimator is rendered R times with independent seeds.  For any linear
statistic (a pixel, a 4x4 block mean, a view mean) the run-to-run spread gives
a standard error, and the difference of two unbiased estimators divided by
the combined standard error is approximately N(0, 1).
"""

from __future__ import annotations

import numpy as np


def block_means(img: np.ndarray, block: int) -> np.ndarray:
    """Mean over block x block pixel tiles: (H, W, C) -> (H/block, W/block, C)."""
    h, w, c = img.shape
    return (
        img[: h - h % block, : w - w % block]
        .reshape(h // block, block, w // block, block, c)
        .mean(axis=(1, 3))
    )


def zscores(runs_a: np.ndarray, runs_b: np.ndarray) -> np.ndarray:
    """(mean_a - mean_b) / sqrt(se_a^2 + se_b^2) elementwise; runs along axis 0.

    ``runs_b`` may be a single high-accuracy reference (shape without the run
    axis), taken as exact.
    """
    ma = runs_a.mean(axis=0)
    va = runs_a.var(axis=0, ddof=1) / runs_a.shape[0]
    if runs_b.ndim == runs_a.ndim:
        mb = runs_b.mean(axis=0)
        vb = runs_b.var(axis=0, ddof=1) / runs_b.shape[0]
    else:
        mb, vb = runs_b, 0.0
    se = np.sqrt(va + vb)
    z = (ma - mb) / np.where(se > 0, se, np.inf)
    return np.where((se > 0) | (ma != mb), z, 0.0)


def chi2_per_dof(z: np.ndarray) -> float:
    """Mean of z^2: about 1 for unbiased estimators, much more for biased ones."""
    z = np.asarray(z).ravel()
    return float(np.mean(z * z))


def chi2_limit(n: int, sigmas: float = 5.0, tail_allowance: float = 0.25) -> float:
    """Upper bound for chi2_per_dof of n near-normal z scores.

    The z scores use a standard error estimated from few runs of a
    heavy-tailed estimator, so their spread is somewhat wider than N(0, 1);
    ``tail_allowance`` absorbs that (measured on correct estimators), while
    ``sigmas`` bounds the chi-square fluctuation sqrt(2 / n).
    """
    return 1.0 + tail_allowance + sigmas * float(np.sqrt(2.0 / n))
