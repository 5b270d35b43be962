"""Plots (matplotlib, Agg, PNG): convergence curves and the multi-view selection funnel."""

from __future__ import annotations

from pathlib import Path

FUNNEL = ("candidate_shifts", "passed_cheap_tests", "visible", "kept_by_roulette")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def convergence(curves: dict[str, list[dict]], labels: dict[str, str], path: Path) -> Path:
    """RMSE (all views) against wall seconds, log-log, one line per method."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 4), dpi=100)
    for key, points in curves.items():
        xs = [p["seconds"] for p in points]
        ys = [p["rmse"] for p in points]
        ax.plot(xs, ys, marker="o", label=labels.get(key, key))
    if curves:
        # A guide line of slope -1/2 (RMSE ~ time^-1/2 for an unbiased estimator).
        first = next(iter(curves.values()))
        x0, y0 = first[0]["seconds"], first[0]["rmse"]
        x1 = max(p["seconds"] for pts in curves.values() for p in pts)
        if x0 > 0 and y0 > 0 and x1 > x0:
            ax.plot([x0, x1], [y0, y0 * (x1 / x0) ** -0.5], "k:", lw=1, label="slope -1/2")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("wall time [s]")
    ax.set_ylabel("RMSE (linear RGB, all views)")
    ax.set_title("Convergence")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def funnel(stats: dict, path: Path) -> Path | None:
    """Bar chart of the multi-view selection funnel; None when the stats lack it."""
    if not all(k in stats for k in FUNNEL):
        return None
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3), dpi=100)
    values = [stats[k] for k in FUNNEL]
    ax.barh([k.replace("_", " ") for k in FUNNEL][::-1], values[::-1], color="#4a7ab0")
    for i, v in enumerate(values[::-1]):
        ax.text(v, i, f" {v:,.0f}", va="center", fontsize=8)
    ax.set_xlabel("shifts (all passes of the S-second render)")
    ax.set_title("Multi-view selection funnel")
    ax.set_xlim(0, max(values + [1]) * 1.25)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
