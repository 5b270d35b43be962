"""The demo's comparison report: ``comparison.png``, ``comparison.md``, ``comparison.json``.

``mvpt demo`` (:func:`mvpt.api.render_demo`) renders :func:`demo_jobs` as halves at
equal time (:func:`mvpt.compare.equal_time.halves`); this module writes what it
found: the centre view of each method side by side, and the RMSE of every view,
estimated from the two halves of each render (no reference needed).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from ..io import to_srgb8, write_stats
from ..job import Job

DEMO_SECONDS = 20.0
SCENE, RIG, SIZE = "cornell-box", "grid:3x3:0.05", 256


def demo_jobs() -> tuple[Job, Job]:
    """(multi-view, independent): the built-in scene seen by a 3x3 camera grid."""
    job = Job(scene=SCENE, rig=RIG, resolution=(SIZE, SIZE))
    job.settings.method = "multiview"
    return job, replace(job, settings=replace(job.settings, method="independent"))


def _ratio(a: float, b: float) -> float:
    return (a / b) ** 2 if b > 0 else float("inf")


def rows(multiview, independent) -> list[dict]:
    """Per view: spp and the halves' RMSE estimates of both methods, their MSE ratio."""
    out = []
    for o in multiview.observers:
        mv, ind = multiview.stats, independent.stats
        out.append(
            {
                "view": o.name,
                "rmse_independent": ind["rmse_estimate"][o.name],
                "rmse_multiview": mv["rmse_estimate"][o.name],
                "mse_ratio": _ratio(ind["rmse_estimate"][o.name], mv["rmse_estimate"][o.name]),
                "mse_ratio_tonemapped": _ratio(
                    ind["rmse_estimate_tonemapped"][o.name], mv["rmse_estimate_tonemapped"][o.name]
                ),
                "spp_independent": ind["spp"][o.name],
                "spp_multiview": mv["spp"][o.name],
            }
        )
    return out


def picture(path: Path, multiview, independent, seconds: float) -> Path:
    """The centre view, independent | multi-view, each labelled with its time and spp."""
    from PIL import Image, ImageDraw

    centre = multiview.observers[len(multiview.observers) // 2].name
    side = np.concatenate(
        [to_srgb8(independent.images[centre]), to_srgb8(multiview.images[centre])], axis=1
    )
    image = Image.fromarray(side)
    draw = ImageDraw.Draw(image)
    width = side.shape[1] // 2
    for i, (label, result) in enumerate((("independent", independent), ("multi-view", multiview))):
        spp = result.stats["spp"][centre]
        draw.text((i * width + 6, 4), f"{label}, {seconds:g} s, {spp:.0f} spp", fill=(255, 255, 0))
    image.save(path)
    return path


def markdown(table: list[dict], seconds: float) -> str:
    lines = [
        f"# Equal-time comparison: {SCENE}, {RIG}, {SIZE}x{SIZE}, {seconds:g} s per method",
        "",
        "RMSE of linear radiance, estimated from two independent halves of each render",
        "(sqrt(mean((h1 - h2)^2) / 4); valid for unbiased estimators, no reference needed).",
        "MSE ratio = independent / multiview = the time-to-equal-quality speed-up; the",
        "tone-mapped ratio (clip to [0, 1], gamma 2.2) is approximate and ignores fireflies.",
        "",
        "| view | spp independent | spp multiview (native) | RMSE independent | RMSE multiview"
        " | MSE ratio | MSE ratio, tone-mapped |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in table:
        lines.append(
            f"| {r['view']} | {r['spp_independent']:.0f} | {r['spp_multiview']:.0f} |"
            f" {r['rmse_independent']:.5f} | {r['rmse_multiview']:.5f} | {r['mse_ratio']:.2f} |"
            f" {r['mse_ratio_tonemapped']:.2f} |"
        )
    mean, mean_tm = _means(table)
    lines += ["", f"Mean MSE ratio over views: {mean:.2f} (tone-mapped: {mean_tm:.2f})", ""]
    return "\n".join(lines)


def _means(table: list[dict]) -> tuple[float, float]:
    return (
        float(np.mean([r["mse_ratio"] for r in table])),
        float(np.mean([r["mse_ratio_tonemapped"] for r in table])),
    )


def write(out_dir: str | Path, multiview, independent, seconds: float) -> list[Path]:
    """Write comparison.png, .md and .json of two halves renders (RenderResults with
    ``rmse_estimate`` stats) into ``out_dir``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    table = rows(multiview, independent)
    mean, mean_tm = _means(table)
    md = out / "comparison.md"
    md.write_text(markdown(table, seconds))
    summary = {
        "seconds_per_method": seconds,
        "views": table,
        "mean_mse_ratio": mean,
        "mean_mse_ratio_tonemapped": mean_tm,
    }
    js = write_stats(out / "comparison.json", summary)
    return [picture(out / "comparison.png", multiview, independent, seconds), md, js]
