"""The real CLI, renderer and writers together, on tiny renders."""

import json

import numpy as np
import OpenEXR
from PIL import Image
from typer.testing import CliRunner

from mvpt.cli import app
from mvpt.io import read_exr


def _render(tmp_path, *args):
    out = tmp_path / "out"
    result = CliRunner().invoke(
        app, ["render", "--resolution", "16x12", "--quiet", "--out", str(out), *args]
    )
    assert result.exit_code == 0, result.output
    return out, json.loads((out / "stats.json").read_text())


def test_multiview_render_writes_views_and_funnel(tmp_path):
    out, stats = _render(tmp_path, "--rig", "grid:2x2:0.05", "--method", "multiview", "--spp", "4")
    names = sorted(p.stem for p in (out / "views").glob("*.exr"))
    assert names == ["cam-r0c0", "cam-r0c1", "cam-r1c0", "cam-r1c1"]
    with OpenEXR.File(str(out / "views" / "cam-r0c0.exr")) as f:
        assert f.parts[0].width() == 16 and f.parts[0].height() == 12
    img = read_exr(out / "views" / "cam-r0c0.exr")
    assert np.isfinite(img).all() and img.mean() > 0
    assert Image.open(out / "contact-sheet.png").size[0] > 32
    # The selection funnel only narrows, and every path reaches its own view.
    funnel = [stats[k] for k in ("candidate_shifts", "passed_cheap_tests", "visible")]
    assert funnel == sorted(funnel, reverse=True) and stats["kept_by_roulette"] <= funnel[-1]
    assert stats["contributions"] == stats["paths"] + stats["kept_by_roulette"]
    assert 1.0 < stats["contributions_per_path"] <= 4.0
    assert stats["spp"]["cam-r0c0"] == 4
    # A 2x2 rig runs fused: one kernel per chunk, its seconds under "fused".
    stages = {"prefix", "cull", "visibility", "selection", "suffix", "splat"}
    assert set(stats["seconds_split"]) == stages | {"fused"}
    assert (
        stats["seconds_split"]["fused"] > 0 and sum(stats["seconds_split"][k] for k in stages) == 0
    )


def test_sharing_off_shares_nothing(tmp_path):
    _, stats = _render(
        tmp_path, "--rig", "stereo:0.065", "--method", "multiview", "--spp", "2", "--no-share"
    )
    assert stats["contributions_per_path"] == 1.0
    assert stats["kept_by_roulette"] == 0
    # stats.json records the study switches, the defaults filled in.
    assert stats["multiview"]["share"] is False
    assert stats["multiview"]["view_patterns"] is False
    assert stats["multiview"]["weights"] == "unbiased"


def test_time_budget(tmp_path):
    _, stats = _render(tmp_path, "--time", "1", "--sampler", "independent")
    assert stats["passes"] >= 1 and stats["seconds"] < 10
