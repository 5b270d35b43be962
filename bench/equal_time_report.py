"""The Markdown and the plots of ``bench_equal_time.py``'s results file.

``render_markdown(data)`` gives ``equal-time-<backend>.md``; ``plot_ratios`` the
bar plot of the ratios (``.png``), ``plot_contributions`` the contributions per
path against the number of observers (``multiview-contributions.png``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from common import ERROR_BLOCK, fmt, machine_line, markdown_table, pct, sci

SAMPLER = "multijitter"
FULL_RESOLUTION = 256
FULL_SECONDS = 60.0
METHODS = ("independent", "multiview")
STAGES = ("prefix", "visibility", "selection", "suffix", "splat")
#: The equal-time renders' split also has the fused chunks' seconds (one
#: kernel each: mvpt.integrators.fused), which have no stages to tell apart.
SPLIT_KEYS = (*STAGES, "fused")


def is_reduced(data: dict) -> bool:
    return data["resolution"] < FULL_RESOLUTION or data["seconds"] < FULL_SECONDS


def _ratios_md(et: dict) -> list[str]:
    """Intro and the ratios independent / multi-view, a row per config."""
    out = []
    if is_reduced(et):
        out.append(
            f"**Reduced run**: `--resolution {et['resolution']} --seconds {et['seconds']:g}` "
            f"(the full run is `--resolution {FULL_RESOLUTION} --seconds {FULL_SECONDS:g}`); "
            "the ratios at full size may differ.\n\n"
        )
    out.append(
        f"Each method renders every view of a config at {et['resolution']}x{et['resolution']} "
        f"for {et['seconds']:g} s (`RenderSettings(time=...)`, sampler {SAMPLER}, max depth "
        f"{et['max_depth']}, {et['repeats']} repetition(s), after one untimed warm-up pass "
        "and one untimed render of a whole wavefront each; the two methods of a repetition "
        "render in turn, one pass at a time, each counting only its own time). Metrics per "
        "view against a two-half independent reference, averaged over views; *corrected* = "
        "the reference's own variance removed "
        "(`mean((x-ref)^2) - mean((h1-h2)^2)/4`). Ratio = independent / multi-view "
        "(> 1: multi-view better; with MSE ~ 1/time it is the time-to-equal-quality "
        "speed-up). Targets apply to the corrected linear MSE ratio. "
        + (
            "**The multi-view method with `view_patterns` on** (not the default). "
            if et.get("view_patterns")
            else "The multi-view method with its defaults (`view_patterns` off). "
        )
        + f"{ERROR_BLOCK}x{ERROR_BLOCK}-block MSE: the linear MSE of the means of "
        f"{ERROR_BLOCK}x{ERROR_BLOCK} pixel blocks (corrected the same way), the error at "
        "scales above a pixel, where errors correlated between pixels (the multi-view "
        "method's view patterns) do not average out.\n\n"
    )
    headers = [
        "config",
        "views",
        "spp ind",
        "spp mv",
        "s ind / mv",
        "MSE ratio",
        "MSE ratio (raw)",
        "MSE x time ratio",
        "relMSE ratio",
        "tonemapped MSE ratio",
        f"{ERROR_BLOCK}x{ERROR_BLOCK}-block MSE ratio",
        "fireflies ind / mv",
        "target",
        "met?",
    ]
    rows = []
    for e in et["configs"]:
        r, ind, mv = e["ratios"], e["independent"], e["multiview"]
        met = "—" if e["target_met"] is None else ("met" if e["target_met"] else "NOT met")
        rows.append(
            [
                f"`{e['config']}`",
                str(e["observers"]),
                f"{np.mean(ind['spp']):.0f}",
                f"{np.mean(mv['spp']):.0f}",
                f"{np.mean(ind['seconds']):.1f} / {np.mean(mv['seconds']):.1f}",
                fmt(r["mse"]),
                fmt(r["mse_raw"]),
                fmt(r["mse_time_normalized"]),
                fmt(r["relmse"]),
                fmt(r["tonemap_mse"]),
                fmt(r.get("block_mse")),
                f"{ind['fireflies']:.1f} / {mv['fireflies']:.1f}",
                "—" if e["target"] is None else f">= {e['target']:g}",
                met,
            ]
        )
    out.append(markdown_table(headers, rows))
    return out


def _absolute_md(et: dict) -> list[str]:
    """The absolute values of each method, a row per config and method."""
    out = []
    out.append("\nAbsolute values (mean over views; fireflies per view):\n\n")
    headers = [
        "config",
        "method",
        "MSE raw",
        "ref var",
        "MSE corrected",
        "relMSE corr.",
        "tonemapped MSE raw",
        "tonemapped MSE corr.",
        "fireflies",
        "mean vs ref",
    ]
    rows = []
    for e in et["configs"]:
        for method in METHODS:
            x = e[method]
            rows.append(
                [
                    f"`{e['config']}`",
                    method,
                    sci(x["mse_raw"]),
                    sci(x["mse_ref_var"]),
                    sci(x["mse"]),
                    sci(x["relmse"]),
                    sci(x["tonemap_mse_raw"]),
                    sci(x["tonemap_mse"]),
                    f"{x['fireflies']:.1f}",
                    f"{100 * x['mean_rel_diff']:+.2f} %",
                ]
            )
    out.append(markdown_table(headers, rows))
    return out


def _multiview_md(et: dict) -> list[str]:
    """The multi-view statistics of the timed renders: funnel and time split."""
    out = []
    out.append(
        "\nMulti-view statistics of the timed renders (funnel as a fraction of the "
        "candidate shifts = shareable paths x (K - 1); time split over the stages):\n\n"
    )
    headers = [
        "config",
        "contrib. / path",
        "shareable",
        "candidate shifts",
        "passed cheap tests",
        "visible",
        "kept by roulette",
        *[f"{s} s" for s in SPLIT_KEYS],
    ]
    rows = []
    for e in et["configs"]:
        s = e["multiview_stats"]
        f = s["funnel_fraction_of_candidates"]
        rows.append(
            [
                f"`{e['config']}`",
                f"{s['contributions_per_path']:.2f}",
                pct(s["shareable_fraction"]),
                f"{s['funnel']['candidate_shifts']:,}",
                pct(f["passed_cheap_tests"]),
                pct(f["visible"]),
                pct(f["kept_by_roulette"]),
                *[
                    f"{s['seconds_split'].get(k, 0.0):.1f} "
                    f"({pct(s['seconds_split_fraction'].get(k, 0.0), 0)})"
                    for k in SPLIT_KEYS
                ],
            ]
        )
    out.append(markdown_table(headers, rows))
    return out


def _references_md(et: dict) -> list[str]:
    """The references, a row per config, and what the correction means."""
    out = []
    out.append("\nReferences (independent, two halves with different seeds):\n\n")
    headers = [
        "config",
        "spp",
        "x independent spp",
        "render s",
        "cached",
        "ref var / mv raw MSE",
    ]
    rows = [
        [
            f"`{e['config']}`",
            f"{e['reference']['spp']:.0f}",
            fmt(e["reference"]["spp_over_independent"], 1),
            f"{e['reference']['seconds']:.1f}",
            "yes" if e["reference"]["cached"] else "no",
            pct(e["reference"]["ref_var_over_multiview_mse_raw"] or 0.0),
        ]
        for e in et["configs"]
    ]
    out.append(markdown_table(headers, rows))
    out.append(
        "\nThe correction is exact in expectation for the linear MSE. For the relative MSE "
        "the denominator holds the noisy reference and for the tone-mapped MSE the tone map "
        "is not linear, so there the correction is approximate (good while the reference "
        "variance is a small part of the raw value: see the last column). "
        "'MSE x time ratio' rescales the MSE ratio by the render times actually used.\n"
    )
    return out


def _contributions_md(ct: dict) -> list[str]:
    """Contributions per path and overhead against the number of observers."""
    out = []
    out.append(
        f"\n#### Contributions per path vs observers\n\n{ct['scene']}, grid:NxN:0.05, "
        f"{ct['resolution']}x{ct['resolution']}, {ct['spp']} spp (one render each after a "
        "warm-up; not an equal-time run). Overhead (of the render in stages) = "
        f"{' + '.join(ct['overhead_stages'])} stages per path.\n\n"
    )
    headers = [
        "rig",
        "K",
        "contrib. / path",
        "overhead us / path (staged)",
        *[f"{s} us" for s in STAGES],
        "staged us / path",
        "mv us / path",
        "ind us / path",
        "mv us / contribution",
    ]
    rows = [
        [
            f"`{r['rig']}`",
            str(r["observers"]),
            f"{r['contributions_per_path']:.2f}",
            f"{r['overhead_us_per_path']:.2f}",
            *[f"{r['us_per_path_by_stage'][s]:.2f}" for s in STAGES],
            f"{r.get('staged_us_per_path', math.nan):.2f}",
            f"{r['multiview_us_per_path']:.2f}" + (" (fused)" if r.get("fused") else ""),
            f"{r['independent_us_per_path']:.2f}",
            f"{r['us_per_contribution']:.2f}",
        ]
        for r in ct["rows"]
    ]
    out.append(markdown_table(headers, rows))
    smallest = min(ct["rows"], key=lambda r: r["observers"])
    out.append(
        "\nPer-path times of the small rigs are dominated by fixed per-kernel costs "
        f"(K = {smallest['observers']}: {smallest.get('paths', 0):,} paths per render). "
        "Plot: `multiview-contributions.png`.\n"
    )
    return out


def _bias_md(bi: dict) -> list[str]:
    """The bias figures of the approximate weights, and the reference's own noise."""
    out = []
    ref = bi["reference"]
    out.append(
        f"\n#### Bias of the approximate weights\n\n{bi['scene']} `{bi['rig']}` at "
        f"{bi['resolution']}x{bi['resolution']}, {bi['spp']} spp per render, against an "
        f"independent reference of {ref['spp']:.0f} spp. A figure, not a pass/fail: the "
        "independent row is the noise floor of the same figures.\n\n"
    )
    headers = [
        "render",
        "spp",
        "s",
        "mean rel. diff of view means",
        "max \\|.\\| over views",
        f"mean over {bi['block']}x{bi['block']} blocks of \\|diff\\|/ref",
    ]
    rows = [
        [
            r["case"],
            f"{r['spp']:.0f}",
            f"{r['seconds']:.1f}",
            f"{100 * r['view_mean_rel_diff']:+.2f} %",
            f"{100 * r['view_mean_rel_diff_max_abs']:.2f} %",
            f"{100 * r['block_abs_rel_diff']:.2f} %",
        ]
        for r in bi["rows"]
    ]
    hh = ref["half_vs_half"]
    rows.append(
        [
            "reference half vs half",
            f"{ref['spp'] / 2:.0f}",
            f"{ref['seconds']:.1f}",
            f"{100 * hh['view_mean_rel_diff']:+.2f} %",
            f"{100 * hh['view_mean_rel_diff_max_abs']:.2f} %",
            f"{100 * hh['block_abs_rel_diff']:.2f} %",
        ]
    )
    out.append(markdown_table(headers, rows))
    return out


def render_markdown(data: dict) -> str:
    """The results file as Markdown: each part that it has, then the machine."""
    m = data["machine"]
    out = [f"### Equal time: independent vs multi-view, {data['backend']} ({m['variant']})\n\n"]
    if et := data.get("equal_time"):
        out += _ratios_md(et) + _absolute_md(et) + _multiview_md(et) + _references_md(et)
    if ct := data.get("contributions"):
        out += _contributions_md(ct)
    if bi := data.get("bias"):
        out += _bias_md(bi)
    synced = ". Every render pass waited for its kernels (pass sync on)."
    out.append(machine_line(m, synced if data.get("pass_sync") else "."))
    return "".join(out)


def plot_ratios(data: dict, path: Path) -> Path | None:
    et = data.get("equal_time")
    if not et or not et["configs"]:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    configs = et["configs"]
    labels = [e["config"].replace(":", "\n", 1) for e in configs]
    series = [
        ("mse", "linear MSE"),
        ("relmse", "relative MSE"),
        ("tonemap_mse", "tone-mapped MSE"),
        ("block_mse", f"{ERROR_BLOCK}x{ERROR_BLOCK}-block MSE"),
    ]
    x = np.arange(len(configs))
    width = 0.8 / len(series)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.6 * len(configs)), 4.2))
    for i, (key, label) in enumerate(series):
        vals = [e["ratios"].get(key) for e in configs]
        vals = [v if v is not None and math.isfinite(v) else 0.0 for v in vals]
        ax.bar(x + (i - (len(series) - 1) / 2) * width, vals, width, label=label)
    for xi, e in zip(x, configs, strict=True):
        if e["target"] is not None:
            ax.hlines(e["target"], xi - 0.45, xi + 0.45, colors="k", linestyles="--", lw=1.2)
    ax.axhline(1.0, color="grey", lw=0.8)
    ax.set_xticks(x, labels, fontsize=8)
    ax.set_ylabel("independent / multi-view (corrected)")
    title = f"Equal time ({et['seconds']:g} s, {et['resolution']}^2, {data['backend']})"
    if is_reduced(et):
        title += " - reduced run"
    ax.set_title(title)
    ax.plot([], [], "k--", lw=1.2, label="target (linear MSE)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_contributions(data: dict, path: Path) -> Path | None:
    ct = data.get("contributions")
    if not ct:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = ct["rows"]
    k = [r["observers"] for r in rows]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9.5, 3.8))
    a1.plot(k, [r["contributions_per_path"] for r in rows], "o-", label="measured")
    a1.plot(k, k, ":", color="grey", label="K (all observers)")
    a1.set_xlabel("observers K")
    a1.set_ylabel("contributions per path")
    a1.legend(fontsize=8)
    a1.grid(alpha=0.3)
    a2.plot(k, [r["overhead_us_per_path"] for r in rows], "o-", label="sharing overhead")
    a2.plot(k, [r["multiview_us_per_path"] for r in rows], "s-", label="multi-view total")
    a2.plot(k, [r["independent_us_per_path"] for r in rows], "^-", label="independent total")
    a2.set_yscale("log")
    a2.set_xlabel("observers K")
    a2.set_ylabel("microseconds per path (log)")
    a2.legend(fontsize=8)
    a2.grid(alpha=0.3)
    fig.suptitle(
        f"{ct['scene']} grid:NxN:0.05, {ct['resolution']}^2, {ct['spp']} spp, {data['backend']}"
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
