"""Denoising (Open Image Denoise): it lowers the error, its outputs, its absence.

The error test renders the built-in Cornell box at 64x64: a long independent
reference, then noisy renders of a few seeds; the denoised MSE is below the
noisy one by more than a few standard errors of the seeds' spread.
"""

import json
import re

import numpy as np
import pytest
from typer.testing import CliRunner

import mvpt
from mvpt import denoise
from mvpt.cli import app

SIZE = (64, 64)


def _job(spp: int, seed: int, **kw) -> mvpt.Job:
    job = mvpt.Job(scene="cornell-box", resolution=SIZE, **kw)
    job.settings.method = "independent"
    job.settings.spp, job.settings.seed, job.settings.quiet = spp, seed, True
    return job


@pytest.fixture(scope="module")
def reference():
    return mvpt.render(_job(2048, 99)).images["cam"].astype(np.float64)


@pytest.mark.slow
def test_denoising_lowers_the_error(reference):
    # Pixels that see the light keep their noisy value; the others are denoised.
    lit = reference.max(axis=-1) > 2.0
    noisy, denoised = [], []
    for seed in range(4):
        r = mvpt.render(_job(8, seed, denoise=True))
        noisy.append((r.images["cam"] - reference) ** 2)
        denoised.append((r.denoised["cam"] - reference) ** 2)
    gap = np.array([(n - d).mean() for n, d in zip(noisy, denoised, strict=True)])
    # Per seed the same noisy image, before and after: the gap is positive.
    assert gap.mean() > 4 * gap.std(ddof=1) / np.sqrt(len(gap)), gap
    for n, d in zip(noisy, denoised, strict=True):
        assert np.array_equal(n[lit], d[lit])
        assert d[~lit].mean() < 0.5 * n[~lit].mean(), (d[~lit].mean(), n[~lit].mean())


def test_outputs_and_names(tmp_path):
    out = tmp_path / "out"
    result = CliRunner().invoke(
        app, ["render", "--scene", "cornell-box", "--rig", "stereo:0.065", "--resolution",
              "16x16", "--spp", "4", "--denoise", "--quiet", "--out", str(out)],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    for view in ("cam-left", "cam-right"):
        for suffix in ("", ".denoised"):
            for ext in (".exr", ".png"):
                assert (out / "views" / f"{view}{suffix}{ext}").is_file(), (view, suffix, ext)
    assert (out / "contact-sheet.denoised.png").is_file()
    stats = json.loads((out / "stats.json").read_text())
    assert stats["denoise"]["denoised"] is True


def test_a_missing_denoiser_is_one_line_and_the_noisy_views_are_written(tmp_path, monkeypatch):
    monkeypatch.setattr(denoise, "unavailable", lambda: "pyoidn is not installed (test)")
    out = tmp_path / "out"
    result = CliRunner().invoke(
        app, ["render", "--scene", "cornell-box", "--resolution", "16x16", "--spp", "2",
              "--denoise", "--quiet", "--out", str(out)],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    warnings = [line for line in result.output.splitlines() if "not denoised" in line]
    assert warnings == ["mvpt: warning: not denoised: pyoidn is not installed (test)"]
    assert (out / "views" / "cam.exr").is_file()
    assert not (out / "views" / "cam.denoised.exr").exists()
    stats = json.loads((out / "stats.json").read_text())
    assert stats["denoise"] == {"denoised": False, "reason": "pyoidn is not installed (test)"}


def test_denoise_clamps_what_oidn_cannot_take():
    rng = np.random.default_rng(1)
    img = rng.uniform(0, 1, (16, 16, 3)).astype(np.float32)
    img[0, 0] = [np.nan, -1.0, np.inf]
    out = denoise.denoise(img)
    assert out.shape == img.shape and np.isfinite(out).all() and (out >= 0).all()


# -- mvpt compare after denoising ------------------------------------------------


@pytest.fixture(scope="module")
def compare_run(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setenv("MVPT_CACHE", str(tmp_path_factory.mktemp("cache")))
    out = tmp_path_factory.mktemp("cmp") / "out"
    result = CliRunner().invoke(
        app, ["compare", "--scene", "cornell-box", "--rig", "stereo:0.065", "--resolution",
              "16x16", "--time", "0.5", "--no-curves", "--reference-spp", "64", "--out",
              str(out)],
    )  # fmt: skip
    mp.undo()
    assert result.exit_code == 0, result.output
    return out, json.loads((out / "summary.json").read_text())


def test_compare_reports_the_errors_after_denoising(compare_run):
    out, s = compare_run
    for key, m in s["methods"].items():
        d = m["denoised"]
        assert d["mse"] > 0 and d["relmse"] > 0 and 0 < d["flip"] < 1, key
        assert 0 < m["flip"] < 1 and np.isfinite(d["mse_ratio"]) and d["flip_ratio"] > 0
        assert (out / "images" / key / "cam-left.denoised.exr").is_file()
    assert s["methods"]["path"]["denoised"]["mse_ratio"] == pytest.approx(1.0)
    assert "After denoising" in (out / "summary.md").read_text()


def test_compare_without_denoising(tmp_path, monkeypatch):
    monkeypatch.setenv("MVPT_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "out"
    result = CliRunner().invoke(
        app, ["compare", "--scene", "cornell-box", "--resolution", "8x8", "--time", "0.2",
              "--no-curves", "--reference-spp", "16", "--no-denoise", "--out", str(out)],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    s = json.loads((out / "summary.json").read_text())
    assert all("denoised" not in m for m in s["methods"].values())


from test_compare import _chromium, needs_chromium  # noqa: E402


@needs_chromium
def test_report_denoised_toggle(compare_run, tmp_path):
    url = (compare_run[0] / "report.html").resolve().as_uri()
    shown = {}
    for flag in ("0", "1"):
        dom = _chromium(tmp_path, "--dump-dom", f"{url}#method=multiview&denoised={flag}")
        assert 'data-ready="1"' in dom
        assert re.findall(r'data-denoised="(\d)"', dom) == [flag, flag]
        # The one method layer shown: the multi-view method's, noisy or denoised.
        visible = re.findall(
            r'<img data-method="(\w+)" data-kind="(\w+)"[^>]*style="display: block;"', dom
        )
        shown[flag] = set(visible)
    assert shown["0"] == {("multiview", "noisy")}
    assert shown["1"] == {("multiview", "denoised")}
