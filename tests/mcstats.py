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


def zscores(runs_a: np.ndarray, runs_b: np.ndarray, floor: float = 0.0) -> np.ndarray:
    """(mean_a - mean_b) / sqrt(se_a^2 + se_b^2 + floor^2) elementwise; runs along axis 0.

    ``runs_b`` may be a single high-accuracy reference (shape without the run
    axis), taken as exact.  ``floor``: for quantities that are exact up to
    float32 rounding in some entries (their run-to-run spread is rounding too).
    """
    ma = runs_a.mean(axis=0)
    va = runs_a.var(axis=0, ddof=1) / runs_a.shape[0]
    if runs_b.ndim == runs_a.ndim:
        mb = runs_b.mean(axis=0)
        vb = runs_b.var(axis=0, ddof=1) / runs_b.shape[0]
    else:
        mb, vb = runs_b, 0.0
    se = np.sqrt(va + vb + floor**2)
    z = (ma - mb) / np.where(se > 0, se, np.inf)
    return np.where((se > 0) | (ma != mb), z, 0.0)


def chi2_per_dof(z: np.ndarray) -> float:
    """Mean of z^2: about 1 for unbiased estimators, much more for biased ones."""
    z = np.asarray(z).ravel()
    return float(np.mean(z * z))


def chi2_limit(n: int, runs: int, sigmas: float = 4.0) -> float:
    """Upper bound for chi2_per_dof of n z scores from ``runs`` runs per estimator.

    With the standard error estimated from R runs, z is Student-t like with
    nu = R - 1 degrees of freedom (conservatively; Welch's nu is larger), so
    E[z^2] = nu / (nu - 2) and Var[z^2] = 2 nu^2 (nu - 1) / ((nu - 2)^2 (nu - 4));
    the bound is the mean plus ``sigmas`` standard deviations of the mean of n
    such squares.  (With nu = 7, Var[z^2] = 7.8, four times the chi-square
    value 2: a bound from the chi-square variance is only ~2.5 sigma and fails
    correct estimators on one seed in ~50.)
    """
    nu = runs - 1
    if nu <= 4:
        raise ValueError("chi2_limit needs at least 6 runs (finite variance of t^2)")
    expected = nu / (nu - 2)
    variance = 2.0 * nu * nu * (nu - 1) / ((nu - 2) ** 2 * (nu - 4))
    return expected + sigmas * float(np.sqrt(variance / n))


def compare_views(views_a: list[np.ndarray], views_b: list[np.ndarray], runs: int):
    """(max |z| over the views' means, chi2 per dof of the 4x4 block means, its
    limit) of two estimators; each list holds one (runs, H, W, 3) stack per view.

    Blocks of luminance: the three channels of a block are nearly one random
    variable (the same paths), and counted as three z scores they make the
    chi-square's spread sqrt(3) times wider than chi2_limit assumes.
    """
    z_views, z_blocks = [], []
    for a, b in zip(views_a, views_b, strict=True):
        z_views.append(zscores(a.mean(axis=(1, 2)), b.mean(axis=(1, 2))))
        z_blocks.append(
            zscores(
                np.stack([block_means(x, 4).mean(axis=-1) for x in a]),
                np.stack([block_means(x, 4).mean(axis=-1) for x in b]),
            ).ravel()
        )
    zb = np.concatenate(z_blocks)
    return float(np.abs(np.concatenate(z_views)).max()), chi2_per_dof(zb), chi2_limit(zb.size, runs)


def weight_sum_check(sums: np.ndarray, floor: float = 1e-5) -> tuple[float, float, float]:
    """Weight sums C / n of R runs, (R, K, H, W, 1), against their expectation 1
    (mvpt.film): (max |z| of the view means, chi2/dof of the 4x4 block means,
    its limit).  The standard errors are floored at ``floor``: where every
    sample of a block has an exact weight (identical cameras: 1/2 + 1/2) the
    runs differ by float32 rounding only, and z would be rounding over rounding."""
    runs = sums.shape[0]

    def z(values: np.ndarray) -> np.ndarray:
        se = values.std(axis=0, ddof=1) / np.sqrt(runs)
        return (values.mean(axis=0) - 1.0) / np.sqrt(se**2 + floor**2)

    z_views = z(sums.mean(axis=(2, 3, 4)))
    blocks = np.array([[block_means(v, 4) for v in run] for run in sums])
    z_blocks = z(blocks).ravel()
    return float(np.abs(z_views).max()), chi2_per_dof(z_blocks), chi2_limit(z_blocks.size, runs)


def chi2_uniform(hist: np.ndarray) -> float:
    """Chi-square of a histogram against uniform counts."""
    expected = hist.sum() / hist.size
    return float(((hist - expected) ** 2 / expected).sum())


def assert_uniform_and_independent(u: np.ndarray) -> None:
    """u: (n, samples, 2 coordinates) of points meant to be independent and
    uniform on [0, 1): each coordinate on 64 bins and each 2D sample on 4 x 4
    cells uniform (chi-square under its mean plus 4 standard deviations,
    dof + 4 sqrt(2 dof)); all coordinates uncorrelated (|r| < 4 / sqrt(n))."""
    n, samples, _ = u.shape
    for d in range(samples):
        for c in range(2):
            hist, _ = np.histogram(u[:, d, c], bins=64, range=(0, 1))
            assert chi2_uniform(hist) < 63 + 4 * np.sqrt(126), f"sample {d}, coordinate {c}"
        hist, _, _ = np.histogram2d(u[:, d, 0], u[:, d, 1], bins=4, range=[[0, 1], [0, 1]])
        assert chi2_uniform(hist) < 15 + 4 * np.sqrt(30), f"sample {d}: 4 x 4 cells"
    r = np.corrcoef(u.reshape(n, 2 * samples).T)[np.triu_indices(2 * samples, 1)]
    assert np.abs(r).max() < 4 / np.sqrt(n), f"correlations {np.round(r, 3)}"
