"""The equal-time driver (mvpt.compare.equal_time) and the demo's comparison report."""

import json
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image

from mvpt.compare import demo, equal_time
from mvpt.job import RenderSettings


@pytest.fixture(scope="module")
def stereo():
    from mvpt.backend import set_backend

    set_backend()  # the one conftest chose ($MVPT_BACKEND)
    import mitsuba as mi

    from mvpt.observers import parse_rig
    from mvpt.scene.builtin import get_builtin

    builtin = get_builtin("cornell-box")
    base = replace(builtin.camera, width=16, height=16)
    return mi.load_dict(builtin.build()), parse_rig("stereo:0.065", base)


def _jobs(**kw):
    return [
        RenderSettings(method=m, sampler="independent", quiet=True, **kw).validate()
        for m in ("multiview", "independent")
    ]


def test_warm_up_then_in_turn(stereo):
    scene, observers = stereo
    seconds = equal_time.warm_up(scene, observers, _jobs(seed=3), fill_spp=4)
    assert len(seconds) == 2 and all(s > 0 for s in seconds)
    runs = equal_time.in_turn(scene, observers, _jobs(spp=4), names=["mv", "ind"])
    assert [r.method for r in runs] == ["mv", "ind"]
    for r, method in zip(runs, ("multiview", "independent"), strict=True):
        assert r.settings.method == method and "paths" in r.stats
        assert r.spp == {o.name: 4.0 for o in observers} and r.seconds > 0
        assert all(
            img.dtype == np.float32 and img.shape == (16, 16, 3) for img in r.images.values()
        )


def test_in_turn_matches_renders_alone(stereo):
    scene, observers = stereo
    jobs = _jobs(spp=4, seed=5)
    together = equal_time.race(scene, observers, jobs)
    for job, run in zip(jobs, together, strict=True):
        alone = equal_time.render_one(scene, observers, job)
        for o in observers:
            np.testing.assert_allclose(
                run.images[o.name], alone.images[o.name], rtol=1e-5, atol=1e-7
            )


def test_halves_have_two_seeds(stereo):
    scene, observers = stereo
    pairs = equal_time.halves(scene, observers, _jobs(seed=7), 0.4)
    assert len(pairs) == 2
    for a, b in pairs:
        assert (a.settings.seed, b.settings.seed) == (7, 8)
        assert a.settings.time == b.settings.time == pytest.approx(0.2)


def test_halves_rmse():
    a = np.zeros((4, 4, 3))
    b = np.full((4, 4, 3), 0.4)
    assert equal_time.halves_rmse(a, b) == pytest.approx(0.2)
    assert equal_time.halves_rmse(a, b + 5, tonemapped=True) == pytest.approx(0.5)


def _result(spp, rmse, names=("v0", "v1", "v2")):
    img = np.full((8, 8, 3), 0.25, np.float32)
    return SimpleNamespace(
        observers=[SimpleNamespace(name=n) for n in names],
        images=dict.fromkeys(names, img),
        stats={
            "spp": dict.fromkeys(names, spp),
            "rmse_estimate": dict.fromkeys(names, rmse),
            "rmse_estimate_tonemapped": dict.fromkeys(names, rmse / 2),
        },
    )


def test_demo_report(tmp_path):
    written = demo.write(tmp_path, _result(40, 0.01), _result(100, 0.02), 2.0)
    assert sorted(p.name for p in written) == [
        "comparison.json",
        "comparison.md",
        "comparison.png",
    ]
    s = json.loads((tmp_path / "comparison.json").read_text())
    assert s["seconds_per_method"] == 2.0 and len(s["views"]) == 3
    assert s["mean_mse_ratio"] == pytest.approx(4.0)
    assert s["views"][1]["spp_multiview"] == 40 and s["views"][1]["spp_independent"] == 100
    md = (tmp_path / "comparison.md").read_text()
    assert "| v1 | 100 | 40 | 0.02000 | 0.01000 | 4.00 | 4.00 |" in md
    assert "Mean MSE ratio over views: 4.00" in md
    assert Image.open(tmp_path / "comparison.png").size == (16, 8)


def test_demo_jobs_differ_only_in_method():
    mv, ind = demo.demo_jobs()
    assert (mv.settings.method, ind.settings.method) == ("multiview", "independent")
    assert replace(ind.settings, method="multiview") == mv.settings
    assert (mv.scene, mv.rig, mv.resolution) == ("cornell-box", "grid:3x3:0.05", (256, 256))
