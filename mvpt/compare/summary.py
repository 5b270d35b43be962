"""The summary of a comparison: a dict (``summary.json``), ``summary.md``, and the
files written beside them (method images as EXR, the reference, the plots, the report)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io import write_exr, write_stats
from . import metrics, plots, reference
from .metrics import optional_text


def _curve(budgets, runs, evals) -> list[dict]:
    return [
        {
            "budget": b,
            "seconds": r.seconds,
            "mse": e["overall"]["mse"],
            "rmse": e["overall"]["rmse"],
            "relmse": e["overall"]["relmse"],
            "block_mse": e["overall"].get("block_mse"),
        }
        for b, r, e in zip(budgets, runs, evals, strict=True)
    ]


def _denoised(base: dict, base_run, ev: dict, run) -> dict:
    """A method's errors after denoising, its MSE ratios over the path run's
    (denoised too; a denoised error is not ~ 1 / time, so these are equal-time
    ratios) and its FLIP ratio."""
    b, e = base["overall"]["denoised"], ev["overall"]["denoised"]
    out = {**e, **metrics.speedup(b, base_run.seconds, e, run.seconds)}
    if e.get("flip") and b.get("flip"):
        out["flip_ratio"] = b["flip"] / e["flip"]
    return out


def build(
    *, job, loaded, observers, variant, seconds, budgets, runs, evals, ref, key, sampler_trial,
    best_sampler, labels, stat_keys, notes, pixel_share=None,
) -> dict:  # fmt: skip
    """Everything the report shows, as plain data (the final budget S for the tables);
    ``pixel_share``: each pixel class's fraction of the pixels (metrics.pixel_share)."""
    base_run, base = runs["path"][-1], evals["path"][-1]
    methods = {}
    for name, method_runs in runs.items():
        run, ev = method_runs[-1], evals[name][-1]
        per_view = {}
        for view, e in ev["per_view"].items():
            b = base["per_view"][view]
            per_view[view] = {
                **e,
                **metrics.speedup(b, base_run.seconds, e, run.seconds),
            }
        label = labels.get(name, name) + (f" ({best_sampler})" if name == "path" else "")
        methods[name] = {
            "label": label,
            "seconds": run.seconds,
            "spp_mean": float(np.mean(list(run.spp.values()))),
            **ev["overall"],
            **metrics.speedup(base["overall"], base_run.seconds, ev["overall"], run.seconds),
            "per_view": per_view,
            "curve": _curve(budgets, method_runs, evals[name]),
            "stats": {k: run.stats[k] for k in stat_keys if k in run.stats},
        }
        if "denoised" in ev["overall"]:
            methods[name]["denoised"] = _denoised(base, base_run, ev, run)
        if "flip" in ev["overall"] and base["overall"].get("flip"):
            methods[name]["flip_ratio"] = base["overall"]["flip"] / ev["overall"]["flip"]
        if "seeds" in ev["overall"]:  # the errors from the repeats' spread, no reference
            seeds, b = ev["overall"]["seeds"], base["overall"]["seeds"]
            methods[name]["seeds"] = {
                **seeds,
                **metrics.speedup(b, base_run.seconds, seeds, run.seconds),
            }
        if "repeats" in ev["overall"]:  # each repeat against the path run of its round
            methods[name]["repeat_speedups"] = [
                metrics.speedup(b, b["seconds"], e, e["seconds"])
                for b, e in zip(base["overall"]["repeats"], ev["overall"]["repeats"], strict=True)
            ]
    return {
        "scene": loaded.name,
        "scene_source": loaded.source,
        "job_hash": reference.job_hash(key),
        "variant": variant,
        "time": seconds,
        "budgets": budgets,
        "observers": [o.name for o in observers],
        "resolution": {o.name: [o.width, o.height] for o in observers},
        "max_depth": job.settings.max_depth,
        "sampler": job.settings.sampler,
        "mitsuba_sampler": best_sampler,
        "mitsuba_sampler_trial": {
            s: {"rmse": v["rmse"], "mse": v["mse"]} for s, v in sampler_trial.items()
        },
        "reference": {
            "source": ref.source,
            "path": str(ref.path) if ref.path else None,
            "spp": ref.meta.get("spp"),
            "seconds": ref.meta.get("seconds"),
            "halves": ref.halves is not None,
        },
        "reference_cached": ref.source != "rendered",
        "pixel_share": pixel_share,
        "methods": methods,
        "notes": notes,
    }


def headline_row(s: dict) -> str:
    """One Markdown table row: scene, views, resolution, S, path RMSE, speed-ups."""
    m = s["methods"]
    w, h = next(iter(s["resolution"].values()))
    cells = [
        s["scene"],
        str(len(s["observers"])),
        f"{w}x{h}",
        f"{s['time']:g}",
        f"{m['path']['rmse']:.4g} ({s['mitsuba_sampler']})",
        *(
            f"{m[k]['rmse']:.4g} / {m[k]['speedup']:.2f}x / {m[k]['speedup_relmse']:.2f}x"
            for k in m
            if k != "path"
        ),
        optional_text(m.get("multiview", {}).get("stats", {}).get("contributions_per_path"), ".2f"),
    ]
    return "| " + " | ".join(cells) + " |"


def headline_header(s: dict) -> str:
    ours = [
        f"{s['methods'][k]['label']}: RMSE / speed-up (MSE) / (relMSE)"
        for k in s["methods"]
        if k != "path"
    ]
    cols = ["scene", "views", "resolution", "S [s]", "Mitsuba path RMSE", *ours, "contrib./path"]
    return "| " + " | ".join(cols) + " |\n|" + "---|" * len(cols)


def markdown(s: dict) -> str:
    m = s["methods"]
    ref = s["reference"]
    lines = [
        f"# Equal-time comparison: {s['scene']}, {len(s['observers'])} views, {s['time']:g} s"
        " per method",
        "",
        headline_header(s),
        headline_row(s),
        "",
        f"Reference: {ref['source']}, {optional_text(ref['spp'], '.0f')} spp"
        f" ({'two halves, its noise subtracted' if ref['halves'] else 'no halves'}).",
        f"Mitsuba `path` sampler: {s['mitsuba_sampler']} (trial: "
        + ", ".join(f"{k} RMSE {v['rmse']:.4g}" for k, v in s["mitsuba_sampler_trial"].items())
        + ").",
        "Speed-up = (MSE x seconds of path) / (MSE x seconds of the method): the time-to-equal-"
        "quality ratio when MSE ~ 1/time; (relMSE) is the same with relative MSE, which the"
        " bright edges of directly seen lights do not dominate.",
        "",
        "Speed-up (block) is the same with the MSE of 8 x 8 block means, which shows the"
        " low-frequency error; error shares: of each method's squared error (not corrected"
        " for the reference's noise), the part in pixels seeing a light / a geometric edge /"
        " a surface the multi-view method does not share or a sharp gloss (they overlap).",
        "",
        "| method | seconds | spp/view | RMSE | relMSE | MSE ratio | speed-up (MSE) |"
        " speed-up (relMSE) | speed-up (block) | error emit / edge / sharp / other |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for v in m.values():
        lines.append(
            f"| {v['label']} | {v['seconds']:.2f} | {v['spp_mean']:.0f} | {v['rmse']:.4g} |"
            f" {v['relmse']:.4g} | {v['mse_ratio']:.2f} | {v['speedup']:.2f} |"
            f" {v['speedup_relmse']:.2f} | {optional_text(v.get('speedup_block'), '.2f')} |"
            f" {metrics.share_text(v.get('error_share'))} |"
        )
    choices = [
        (v["label"], v["stats"]["share_choice"])
        for v in m.values()
        if "share_choice" in v.get("stats", {})
    ]
    if choices:  # a time-budget multi-view render chose whether to share (mvpt.integrators.choice)
        lines += ["", *(f"Share choice of {label}: {c['reason']}." for label, c in choices)]
    if all("seeds" in v for v in m.values()):
        lines += [
            "",
            "Without the reference: each method's MSE from the spread of its"
            f" {m['path']['seeds']['renders']} renders at other seeds (blind to a bias,"
            " free of the reference's noise), speed-up (MSE) / (relMSE): "
            + ", ".join(
                f"{v['label']} {v['seeds']['speedup']:.2f} / {v['seeds']['speedup_relmse']:.2f}"
                for v in m.values()
            )
            + ".",
        ]
    if any("denoised" in v for v in m.values()):
        lines += [
            "",
            "After denoising (Open Image Denoise, albedo and normal of the first hit; the"
            " reference is not denoised).  FLIP: mean HDR-FLIP error (0 = identical), and"
            " path's over the method's (FLIP ratio, > 1: the method is closer).",
            "",
            "| method | RMSE | relMSE | MSE ratio | relMSE ratio | FLIP noisy | FLIP denoised"
            " | FLIP ratio noisy | FLIP ratio denoised |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for v in m.values():
            d = v.get("denoised")
            if d is None:
                continue
            relmse_ratio = m["path"]["denoised"]["relmse"] / d["relmse"] if d["relmse"] else None
            lines.append(
                f"| {v['label']} | {d['rmse']:.4g} | {d['relmse']:.4g} | {d['mse_ratio']:.2f} |"
                f" {optional_text(relmse_ratio)} | {optional_text(v.get('flip'), '.4f')} |"
                f" {optional_text(d.get('flip'), '.4f')} |"
                f" {optional_text(v.get('flip_ratio'))} | {optional_text(d.get('flip_ratio'))} |"
            )
    if s.get("pixel_share"):
        pixels = metrics.share_text(s["pixel_share"])
        lines += ["", f"Pixels emit / edge / sharp / other: {pixels}."]
    lines += ["", "| view | " + " | ".join(f"{v['label']} RMSE" for v in m.values()) + " |"]
    lines.append("|---|" + "---|" * len(m))
    for view in s["observers"]:
        cells = [f"{v['per_view'][view]['rmse']:.4g}" for v in m.values()]
        lines.append(f"| {view} | " + " | ".join(cells) + " |")
    mv = m.get("multiview", {}).get("stats", {})
    if "candidate_shifts" in mv:
        lines += [
            "",
            "Multi-view selection funnel: "
            + " -> ".join(f"{k} {mv[k]:,.0f}" for k in plots.FUNNEL if k in mv)
            + f"; contributions per path {optional_text(mv.get('contributions_per_path'), '.3f')}.",
        ]
        split = mv.get("seconds_split") or {}
        if split:
            total = sum(split.values()) or 1.0
            lines.append(
                "Seconds split: "
                + ", ".join(f"{k} {t:.2f} s ({100 * t / total:.0f} %)" for k, t in split.items())
                + "."
            )
    if any(v["reference_noise_limited"] for v in m.values()):
        lines += ["", "Warning: the reference is too noisy for some errors; give a longer one."]
    lines += [f"Note: {n}" for n in s["notes"]]
    return "\n".join(lines) + "\n"


def write(out: Path, s: dict, runs: dict, ref, observers, denoised: dict | None = None) -> None:
    """Write the method images (``denoised``: each method's denoised views too), the
    reference, the plots, the summaries and the report."""
    from .report import html

    out.mkdir(parents=True, exist_ok=True)
    for name, method_runs in runs.items():
        for o in observers:
            write_exr(out / "images" / name / f"{o.name}.exr", method_runs[-1].images[o.name])
            if denoised:
                path = out / "images" / name / f"{o.name}.denoised.exr"
                write_exr(path, denoised[name][o.name])
    reference.save(out / "reference", ref)
    curves = {k: v["curve"] for k, v in s["methods"].items()}
    labels = {k: v["label"] for k, v in s["methods"].items()}
    s["plots"] = ["convergence.png"]
    plots.convergence(curves, labels, out / "convergence.png")
    if plots.funnel(s["methods"].get("multiview", {}).get("stats", {}), out / "funnel.png"):
        s["plots"].append("funnel.png")
    write_stats(out / "summary.json", s)
    (out / "summary.md").write_text(markdown(s))
    images = {k: r[-1].images for k, r in runs.items()}
    (out / "report.html").write_text(html(s, images, ref.images, observers, out, denoised))
