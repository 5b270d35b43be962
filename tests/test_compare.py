"""``mvpt compare``: equal-time comparison, reference cache, the HTML report in Chromium.

The renders are tiny (16x16, well under a second per method); the Chromium
tests skip, with the reason, only when no ``chromium`` binary is installed
(``scripts/setup.sh`` installs Debian's package).
"""

import json
import shutil
import subprocess

import numpy as np
import pytest
from mcstats import block_means
from PIL import Image
from typer.testing import CliRunner

from mvpt.cli import app
from mvpt.compare import metrics, reference
from mvpt.errors import MvptError
from mvpt.observers import Observer
from mvpt.scene.animation import Animation, Keyframe, Track

SCENE_XML = """<scene version="3.0.0">
  <bsdf type="diffuse" id="white"><rgb name="reflectance" value="0.8, 0.8, 0.8"/></bsdf>
  <bsdf type="diffuse" id="red"><rgb name="reflectance" value="0.8, 0.1, 0.1"/></bsdf>
  <shape type="rectangle"><transform name="to_world"><rotate x="1" angle="-90"/>
    <translate y="-1"/></transform><ref id="white"/></shape>
  <shape type="rectangle"><transform name="to_world"><rotate x="1" angle="90"/>
    <translate y="1"/></transform><ref id="white"/></shape>
  <shape type="rectangle"><transform name="to_world"><translate z="-1"/></transform>
    <ref id="white"/></shape>
  <shape type="rectangle"><transform name="to_world"><rotate y="1" angle="90"/>
    <translate x="-1"/></transform><ref id="red"/></shape>
  <shape type="rectangle"><transform name="to_world"><rotate y="1" angle="-90"/>
    <translate x="1"/></transform><ref id="white"/></shape>
  <shape type="rectangle">
    <transform name="to_world"><scale value="0.3"/><rotate x="1" angle="90"/>
      <translate y="0.99"/></transform>
    <ref id="white"/><emitter type="area"><rgb name="radiance" value="12, 12, 12"/></emitter>
  </shape>
  <sensor type="perspective" id="cam">
    <float name="fov" value="45"/>
    <transform name="to_world">
      <lookat origin="0, 0, 3.5" target="0, 0, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm">
      <integer name="width" value="16"/><integer name="height" value="16"/>
      <rfilter type="box"/></film>
  </sensor>
</scene>
"""

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="no chromium binary (scripts/setup.sh installs Debian's chromium)"
)


def _compare(*args):
    result = CliRunner().invoke(app, ["compare", *args])
    return result


def _ok(*args):
    result = _compare(*args)
    assert result.exit_code == 0, result.output
    return result


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    folder = tmp_path_factory.mktemp("cache")
    mp.setenv("MVPT_CACHE", str(folder))
    yield folder
    mp.undo()


@pytest.fixture(scope="module")
def xml_job(tmp_path_factory):
    folder = tmp_path_factory.mktemp("xml")
    (folder / "box.xml").write_text(SCENE_XML)
    (folder / "job.toml").write_text('scene = "box.xml"\n\n[render]\nmax_depth = 4\n')
    return folder


@pytest.fixture(scope="module")
def xml_run(xml_job, cache):
    out = xml_job / "out"
    result = _ok(
        str(xml_job / "job.toml"), "--time", "1", "--reference-spp", "128", "--out", str(out)
    )
    return out, json.loads((out / "summary.json").read_text()), result.output


@pytest.fixture(scope="module")
def builtin_run(tmp_path_factory, cache):
    folder = tmp_path_factory.mktemp("builtin")
    (folder / "job.toml").write_text('scene = "cornell-box"\nrig = "stereo:0.065"\n')
    out = folder / "out"
    _ok(str(folder / "job.toml"), "--time", "0.5", "--resolution", "16x16", "--reference-spp",
        "64", "--out", str(out))  # fmt: skip
    return out, json.loads((out / "summary.json").read_text())


def test_xml_scene_writes_every_output(xml_run):
    out, s, output = xml_run
    for name in ("report.html", "summary.json", "summary.md", "convergence.png", "funnel.png"):
        assert (out / name).is_file(), name
    assert set(s["methods"]) >= {"path", "independent", "multiview"}
    assert s["mitsuba_sampler"] in ("multijitter", "ldsampler")
    assert s["observers"] == ["cam"] and s["resolution"] == {"cam": [16, 16]}
    for key, m in s["methods"].items():
        assert (out / "images" / key / "cam.exr").is_file()
        assert m["rmse"] > 0 and np.isfinite(m["speedup"]) and len(m["curve"]) == 3
        assert m["seconds"] < 3
    assert s["methods"]["path"]["speedup"] == pytest.approx(1.0)
    mv = s["methods"]["multiview"]["stats"]
    for k in ("candidate_shifts", "passed_cheap_tests", "visible", "kept_by_roulette"):
        assert k in mv
    assert "contributions_per_path" in mv and "seconds_split" in mv
    assert s["reference_cached"] is False and s["reference"]["halves"]
    assert "speed-up over path" in output
    assert "| box |" in (out / "summary.md").read_text()


def test_second_run_reuses_the_cached_reference(xml_run, xml_job):
    out = xml_job / "out2"
    result = _ok(str(xml_job / "job.toml"), "--time", "0.5", "--no-curves", "--reference-spp",
                 "128", "--adaptive", "--out", str(out))  # fmt: skip
    s = json.loads((out / "summary.json").read_text())
    assert s["reference_cached"] is True and s["reference"]["source"] == "cache"
    assert "reference: cached" in result.output
    assert s["job_hash"] == xml_run[1]["job_hash"]
    if "multiview-adaptive" not in s["methods"]:
        assert any("not available yet" in n for n in s["notes"])


def test_builtin_scene(builtin_run):
    out, s = builtin_run
    assert s["scene"] == "cornell-box" and s["observers"] == ["cam-left", "cam-right"]
    assert 1.0 < s["methods"]["multiview"]["stats"]["contributions_per_path"] <= 2.0
    assert (out / "reference" / "reference.json").is_file()


def test_builtin_scene_block_mse_and_error_shares(builtin_run):
    out, s = builtin_run
    share = s["pixel_share"]
    assert set(share) == set(metrics.CLASSES) and share["emitter"] > 0 and share["edge"] > 0
    assert share["sharp"] == 0 and sum(share.values()) >= 1.0
    for key, m in s["methods"].items():
        assert m["block_mse"] > 0 and m["per_view"]["cam-left"]["blocks"] == 4
        assert np.isfinite(m["speedup_block"]) and m["per_view"]["cam-left"]["speedup_block"] > 0
        e = m["error_share"]
        assert all(0.0 <= e[c] <= 1.0 for c in metrics.CLASSES), (key, e)
        assert sum(e.values()) >= 1.0 - 1e-9
    assert s["methods"]["path"]["speedup_block"] == pytest.approx(1.0)
    for k in ("seconds_split", "seen_emission"):
        assert k in s["methods"]["multiview"]["stats"], k
    assert "speed-up (block)" in (out / "summary.md").read_text()
    # The stereo pair's spread: it shares, and the summary says why.
    assert s["methods"]["multiview"]["stats"]["share_choice"]["chosen"] == "multiview"
    assert "Share choice of mvpt multi-view: multiview: 2 views" in (out / "summary.md").read_text()


def test_repeats_average_the_errors(tmp_path, cache):
    """--repeats R: every method renders R times at S; its errors and seconds are
    the means of the R, and each repeat's speed-up is kept."""
    out = tmp_path / "out"
    args = ["--scene", "cornell-box", "--rig", "stereo:0.065", "--resolution", "16x16"]
    _ok(*args, "--time", "0.3", "--no-curves", "--repeats", "3", "--reference-spp", "64",
        "--out", str(out))  # fmt: skip
    s = json.loads((out / "summary.json").read_text())
    for name, m in s["methods"].items():
        reps = m["repeats"]
        assert len(reps) == 3 and len({r["mse"] for r in reps}) == 3, name
        assert m["mse"] == pytest.approx(np.mean([r["mse"] for r in reps]), rel=1e-9)
        assert m["seconds"] == pytest.approx(np.mean([r["seconds"] for r in reps]), rel=1e-9)
        assert len(m["repeat_speedups"]) == 3
        assert m["seeds"]["renders"] == 3 and m["seeds"]["mse"] > 0
    assert s["methods"]["path"]["seeds"]["speedup"] == pytest.approx(1.0)
    assert "Without the reference" in (out / "summary.md").read_text()
    path = s["methods"]["path"]
    mv = s["methods"]["multiview"]
    assert mv["speedup"] == pytest.approx(
        path["mse"] * path["seconds"] / (mv["mse"] * mv["seconds"]), rel=1e-9
    )
    assert (
        "must be >= 1" in _compare("--scene", "cornell-box", "--time", "1", "--repeats", "0").output
    )


def test_animated_job_is_compared_moving(tmp_path, cache):
    """An animated job (the built-in's own animation, a frames rig) is compared
    moving: every method's image and the reference match an independent render
    of the animated job within noise, and the test tells them from the still
    scene's.  Against independent renders of the job moving (M) and still (S):
    per view and channel, Student's t of the mean of X - M over the pixels
    (independent estimates; the lamp seen directly, whose few bright pixels would
    swamp the spread, left out); of the 4x4 block means, pooled over both views,
    c = sum w (X - S) / sum w^2 with w = M - S, 1 for the moving scene and 0 for
    the still one, its standard error from the residuals X - M."""
    from mvpt import Job, render
    from mvpt.io import read_exr
    from mvpt.scene.animation import Animation

    out = tmp_path / "out"
    args = ["--scene", "cornell-moving-cubes", "--rig", "frames:2:1", "--resolution", "16x16"]
    _ok(*args, "--time", "0.3", "--no-curves", "--no-denoise", "--reference-spp", "64",
        "--out", str(out))  # fmt: skip
    s = json.loads((out / "summary.json").read_text())
    assert any("animated" in n for n in s["notes"])
    assert json.loads((out / "reference" / "reference.json").read_text())["key"]["animation"]

    def independent(animation, seed):
        job = Job(scene="cornell-moving-cubes", rig="frames:2:1", resolution=(16, 16))
        job.animation = animation  # None: the scene's own; Animation(): nothing moves
        job.settings.method, job.settings.spp, job.settings.seed = "independent", 128, seed
        return render(job, progress=False).images

    moving, still = independent(None, 1), independent(Animation(), 2)
    views = sorted(moving)
    M, S = (np.stack([block_means(images[v], 4) for v in views]) for images in (moving, still))
    w = M - S
    lamp = [moving[v].mean(axis=-1) > 1.0 for v in views]  # 4 pixels of a view
    for name in ["path", "independent", "multiview", "reference"]:
        folder = out / ("reference/views" if name == "reference" else f"images/{name}")
        images = [read_exr(folder / f"{v}.exr") for v in views]
        for k, v in enumerate(views):
            d = (images[k] - moving[v])[~lamp[k]]  # (pixels, 3)
            t = d.mean(axis=0) / (d.std(axis=0, ddof=1) / np.sqrt(len(d)))
            assert np.all(np.abs(t) < 4.0), (name, v, t)  # the view's mean
        X = np.stack([block_means(image, 4) for image in images])
        c = float((w * (X - S)).sum() / (w * w).sum())
        se = float(np.sqrt((w * w * (X - M) ** 2).sum()) / (w * w).sum())
        assert abs(c - 1.0) < 4.0 * se, (name, c, se)  # the moving scene's, within noise
        assert 4.0 * se < 1.0, (name, c, se)  # and a still image (c = 0) would fail


def test_mean_errors_of_nested_evaluations():
    a = {"overall": {"mse": 1.0, "limited": False, "block_mse": None}, "n": 2}
    b = {"overall": {"mse": 3.0, "limited": True, "block_mse": 0.5}, "n": 4}
    assert metrics.mean_errors([a, b]) == {
        "overall": {"mse": 2.0, "limited": True, "block_mse": None},
        "n": 3.0,
    }


def test_pixel_classes_of_the_cornell_box():
    """The light's pixels are ``emitter`` (against rays through 8 x 8 points per pixel),
    its outline and the walls' corners ``edge``; the box is diffuse: nothing ``sharp``."""
    import drjit as dr
    from scenes import builtin_views

    from mvpt.camera import CameraArray
    from mvpt.integrators.emitter_cv import iter_corner_grids

    scene, observers = builtin_views("cornell-box", "stereo:0.065", 16)
    classes = metrics.pixel_classes(scene, observers)

    def lit(si):
        on = si.is_valid() & (si.emitter(scene) != None)  # noqa: E711
        return (dr.select(on, 1.0, 0.0),)

    grids = iter_corner_grids(scene, CameraArray(observers), lit, 8)
    for o, (_, grid) in zip(observers, grids, strict=True):
        c = classes[o.name]
        dense = grid[..., 0]
        cover = dense[:-1, :-1].reshape(16, 8, 16, 8).mean(axis=(1, 3))
        # Any of the 9 x 9 points of the pixel, its edges included.
        touch = np.lib.stride_tricks.sliding_window_view(dense, (9, 9))[::8, ::8].max((-2, -1))
        assert c["emitter"].any() and np.all(c["emitter"][cover >= 0.25])
        assert not np.any(c["emitter"] & (touch == 0))
        assert np.all(c["edge"][c["emitter"]]) and 0 < c["edge"].mean() < 1
        assert not c["sharp"].any()
        assert np.array_equal(c["other"], ~(c["emitter"] | c["edge"] | c["sharp"]))


def test_block_mse_by_hand():
    """Block means of the complete 8 x 8 blocks; the border rows and columns are dropped."""
    ref = np.zeros((17, 19, 3))
    x = ref.copy()
    x[:8, :8, 0] = 2.0  # one block's mean off by 2 in one channel
    x[8:16, 8:16, 1] = np.where(np.indices((8, 8)).sum(0) % 2, 1.0, -1.0)  # mean 0
    x[16, :, :] = x[:, 16:, :] = 100.0  # incomplete blocks
    e = metrics.block_errors(x, ref)
    # 2 x 2 blocks x 3 channels: one value 2^2, the rest 0.
    assert e["blocks"] == 4 and e["block_mse"] == pytest.approx(4.0 / 12)
    assert e["block_mse_ref_var"] == 0.0
    h1, h2 = ref + 0.5, ref - 0.5  # ref's variance per block (H1 - H2)^2 / 4 = 1/4
    e = metrics.block_errors(x, ref, (h1, h2))
    assert e["block_mse_raw"] == pytest.approx(4.0 / 12)
    assert e["block_mse"] == pytest.approx(4.0 / 12 - 0.25)
    assert metrics.block_errors(x[:7], ref[:7])["block_mse"] is None


def test_block_mse_noise_correction_is_unbiased():
    """x = truth + a smooth bias + white noise, ref = the mean of two noisy halves: the
    corrected block MSE is bias^2 + sigma^2 / 64 within four standard errors."""
    rng = np.random.default_rng(7)
    shape = (256, 256, 3)
    yy = np.indices(shape[:2])[0][..., None] / shape[0]
    truth = np.full(shape, 0.5)
    bias = 0.02 * np.sin(2 * np.pi * yy) * np.ones(shape)
    sx, sr = 0.3, 0.4
    x = truth + bias + rng.normal(0, sx, shape)
    h1, h2 = (truth + rng.normal(0, sr, shape) for _ in range(2))
    e = metrics.block_errors(x, 0.5 * (h1 + h2), (h1, h2))
    true = float((metrics.block_means(bias) ** 2).mean()) + sx**2 / 64
    # Per block: (X - R)^2 - (H1 - H2)^2 / 4 estimates the true value; its spread.
    xb, b1, b2 = (metrics.block_means(a) for a in (x, h1, h2))
    per = (xb - 0.5 * (b1 + b2)) ** 2 - (b1 - b2) ** 2 / 4
    se = per.std() / np.sqrt(per.size)
    assert abs(e["block_mse"] - true) < 4 * se
    assert abs(e["block_mse_raw"] - true) > 4 * se  # (the reference's noise is large here)
    pixel = metrics.view_errors(x, 0.5 * (h1 + h2), (h1, h2))
    assert pixel["mse"] == pytest.approx(sx**2, rel=0.05) and pixel["block_mse"] == e["block_mse"]


def test_seed_errors_estimate_the_variance():
    """Three renders = truth + white noise of sigma (different per view): the spread
    between them gives sigma^2 within four standard errors, and the relative MSE
    divides by ref^2 + eps; a bias is not seen (the measure is blind to it)."""
    rng = np.random.default_rng(11)
    shape = (64, 64, 3)
    truth = {"a": np.full(shape, 0.5), "b": np.full(shape, 2.0)}
    sigma = {"a": 0.1, "b": 0.3}
    renders = [{n: t + rng.normal(0, sigma[n], shape) for n, t in truth.items()} for _ in range(3)]
    e = metrics.seed_errors(renders, truth)
    want = (sigma["a"] ** 2 + sigma["b"] ** 2) / 2
    # Var of s^2 (ddof 1, R = 3) is 2 sigma^4 / (R - 1) per pixel.
    se = np.sqrt((sigma["a"] ** 4 + sigma["b"] ** 4) / 2 / (shape[0] * shape[1] * 3) / 2)
    assert e["renders"] == 3 and abs(e["mse"] - want) < 4 * se
    rel = (sigma["a"] ** 2 / (0.25 + metrics.REL_EPS) + sigma["b"] ** 2 / (4 + metrics.REL_EPS)) / 2
    assert e["relmse"] == pytest.approx(rel, rel=0.05)
    biased = [{n: v + 1.0 for n, v in r.items()} for r in renders]
    assert metrics.seed_errors(biased, truth)["mse"] == pytest.approx(e["mse"])


def test_error_shares_of_overlapping_classes():
    ref = np.zeros((4, 4, 3))
    x = ref.copy()
    x[0, 0] = 1.0  # squared error 3 (three channels)
    x[3, 3, 0] = 1.0  # 1
    emitter = np.zeros((4, 4), bool)
    emitter[0, 0] = True
    edge = emitter.copy()
    edge[0, 1] = True
    sharp = np.zeros_like(emitter)
    classes = {"emitter": emitter, "edge": edge, "sharp": sharp, "other": ~(emitter | edge)}
    sums = metrics.error_sums(x, ref, classes)
    share = metrics.error_share([sums, sums])
    assert share == {"emitter": 0.75, "edge": 0.75, "sharp": 0.0, "other": 0.25}
    assert sum(share.values()) >= 1.0
    assert metrics.pixel_share({"a": classes}) == {
        "emitter": 1 / 16, "edge": 2 / 16, "sharp": 0.0, "other": 14 / 16}  # fmt: skip
    assert metrics.error_share([metrics.error_sums(ref, ref, classes)])["edge"] == 0.0


def test_reference_of_other_observers_is_refused(xml_job, builtin_run, cache):
    result = _compare(str(xml_job / "job.toml"), "--time", "0.5",
                      "--reference", str(builtin_run[0] / "reference"))  # fmt: skip
    assert result.exit_code == 2
    assert "mvpt: error: --reference: reference" in result.output
    assert "cam-left, cam-right but the job's observers are cam" in result.output


def test_reference_of_other_resolution_is_refused(xml_job, xml_run, cache):
    result = _compare(str(xml_job / "job.toml"), "--time", "0.5", "--resolution", "8x8",
                      "--reference", str(xml_run[0] / "reference"))  # fmt: skip
    assert result.exit_code == 2
    assert "view 'cam' is 16x16 but the job renders it at 8x8" in result.output
    assert result.output.count("\n") == 1  # one line


def _chromium(tmp_path, *args):
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={tmp_path / 'profile'}"]  # fmt: skip
    done = subprocess.run([CHROMIUM, *flags, *args], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


@needs_chromium
def test_report_screenshot_is_not_blank(builtin_run, tmp_path):
    shot = tmp_path / "shot.png"
    url = (builtin_run[0] / "report.html").resolve().as_uri()
    _chromium(tmp_path, f"--screenshot={shot}", "--window-size=1200,900", url)
    img = np.asarray(Image.open(shot).convert("RGB"), dtype=np.float64)
    assert img.shape[:2] == (900, 1200)
    assert img.std() > 10 and len(np.unique(img.reshape(-1, 3), axis=0)) > 50


@needs_chromium
def test_report_slider_changes_what_is_shown(builtin_run, tmp_path):
    url = (builtin_run[0] / "report.html").resolve().as_uri()
    clip = {}
    for value in (25, 75):
        dom = _chromium(tmp_path, "--dump-dom", f"{url}#slider={value}&method=path")
        assert 'data-ready="1"' in dom
        import re

        found = re.findall(r'data-slider="(\d+)" data-method="(\w+)" data-clip-px="(\d+)"', dom)
        assert len(found) == 2 and all(f[:2] == (str(value), "path") for f in found)
        clip[value] = int(found[0][2])
    # The stage is 320 px wide (16 px views enlarged 20x): the clip moves by half of it.
    assert clip[75] - clip[25] == pytest.approx(160, abs=3)


def test_report_is_self_contained(builtin_run):
    html = (builtin_run[0] / "report.html").read_text()
    assert 'type="range"' in html and "data:image/png;base64," in html
    assert "http://" not in html and "https://" not in html and "<link" not in html


def test_metrics_subtract_reference_noise():
    rng = np.random.default_rng(0)
    truth = np.full((32, 32, 3), 0.5)
    h1, h2 = (truth + rng.normal(0, 0.1, truth.shape) for _ in range(2))
    x = truth + rng.normal(0, 0.2, truth.shape)
    e = metrics.view_errors(x, 0.5 * (h1 + h2), (h1, h2))
    assert e["mse_raw"] == pytest.approx(0.04 + 0.005, rel=0.1)
    assert e["mse"] == pytest.approx(0.04, rel=0.1)
    base, better = {"mse": 0.04, "relmse": 0.1}, {"mse": 0.01, "relmse": 0.05}
    assert metrics.speedup(base, 1.0, better, 2.0) == {
        "speedup": 2.0,
        "speedup_relmse": 1.0,
        "mse_ratio": 4.0,
    }
    base["block_mse"], better["block_mse"] = 0.02, 0.001
    assert metrics.speedup(base, 1.0, better, 2.0)["speedup_block"] == pytest.approx(10.0)
    better["block_mse"] = None
    assert metrics.speedup(base, 1.0, better, 2.0)["speedup_block"] is None


def test_worst_region_finds_the_error():
    ref = np.full((16, 16, 3), 0.5)
    err = np.zeros_like(ref)
    err[9:13, 2:6] = 1.0
    assert metrics.worst_region([err], ref, 4) == (2, 9)


def test_reference_key_and_check(tmp_path):
    scene = tmp_path / "s.xml"
    scene.write_text(SCENE_XML)
    cam = Observer(name="cam", origin=(0.0, 0.0, 3.5), target=(0.0, 0.0, 0.0), width=16, height=16)
    key = reference.job_key(str(scene), {}, [cam], 8)
    scene.write_text(SCENE_XML.replace("12, 12, 12", "10, 10, 10"))
    changed = reference.job_key(str(scene), {}, [cam], 8)
    assert reference.job_hash(key) != reference.job_hash(changed)
    img = {"cam": np.zeros((16, 16, 3), np.float32)}
    ref = reference.Reference(img, None, {"key": key})
    reference.check(ref, key, [cam])
    with pytest.raises(MvptError, match="scene file changed"):
        reference.check(ref, changed, [cam])
    moved = Observer(
        name="cam", origin=(0.0, 0.5, 3.5), target=(0.0, 0.0, 0.0), width=16, height=16
    )
    animation = Animation(tracks=(Track("box", (Keyframe(0.0),)),))
    moving = reference.job_key(str(scene), {}, [cam], 8, animation) | {
        "scene_sha256": key["scene_sha256"]}  # fmt: skip
    assert reference.job_hash(moving) != reference.job_hash(key)
    with pytest.raises(MvptError, match="of the scene still, but this job animates it"):
        reference.check(ref, moving, [cam])
    with pytest.raises(MvptError, match="has origin"):
        reference.check(ref, reference.job_key(str(scene), {}, [moved], 8) | {
            "scene_sha256": key["scene_sha256"]}, [moved])  # fmt: skip


def test_submodules_do_not_import_the_package():
    """mvpt.compare's submodules import one another, never the package's __init__ (which
    imports the runner, and with it everything)."""
    from test_imports import import_graph

    graph = import_graph()
    users = [m for m, deps in graph.items() if "mvpt.compare" in deps and m != "mvpt.compare"]
    assert not [m for m in users if m.startswith("mvpt.compare.")]
    assert "mvpt.compare" not in graph["mvpt.api"]
