"""Checkpoints (mvpt.checkpoint): fail fast on --out, OUT/checkpoint/ after
passes, --resume equal to the uninterrupted render (bit for bit with one
thread), a killed process resumed, Ctrl-C, refusals, damaged and unwritable
checkpoints."""

import json
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import drjit as dr
import numpy as np
import pytest
from typer.testing import CliRunner

import mvpt
import mvpt.checkpoint
import mvpt.integrators.sums
from mvpt import api
from mvpt.cli import app
from mvpt.errors import MvptError
from mvpt.integrators.sums import PassSums
from mvpt.io import read_exr
from mvpt.job import Job

ROOT = Path(__file__).resolve().parents[1]
#: A tiny job of several passes: 4 views of 16 x 16, 16 spp in passes of 2.
FLAGS = ["--scene", "cornell-box", "--rig", "grid:2x2:0.1", "--resolution", "16x16"]
FLAGS += ["--spp", "16", "--pass-spp", "2", "--threads", "1", "-q"]


def _job(out: Path, **overrides) -> Job:
    job = Job(scene="cornell-box", rig="grid:2x2:0.1", resolution=(16, 16), out=str(out))
    given = {"spp": 16, "pass_spp": 2, "threads": 1, "quiet": True, **overrides}
    return job.with_overrides(**given)


@contextmanager
def _keep_threads():
    """api.render sets Dr.Jit's thread count (threads = 1): put it back after."""
    old = dr.thread_count()
    try:
        yield
    finally:
        dr.set_thread_count(old)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The uninterrupted render, one thread (the images resumed renders must equal)."""
    out = tmp_path_factory.mktemp("full")
    with _keep_threads():
        result = api.render(_job(out), checkpoints=True)
    return result


def _stop_after(monkeypatch, passes: int) -> None:
    """A hook: the render stops after ``passes`` passes as Ctrl-C stops it."""
    after_pass = mvpt.checkpoint.Checkpoints.after_pass

    def hooked(self, renderer):
        if len(renderer.records) == passes:
            self.stop_requested = True
        return after_pass(self, renderer)

    monkeypatch.setattr(mvpt.checkpoint.Checkpoints, "after_pass", hooked)


def _same_images(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for name in a:
        assert np.array_equal(a[name], b[name]), name


@pytest.mark.timing
def test_unwritable_out_fails_fast_in_one_line(monkeypatch, tmp_path):
    import mvpt.integrators.renderer as renderer

    def no_pass(*args, **kwargs):
        raise AssertionError("a pass was rendered")

    monkeypatch.setattr(renderer.Renderer, "render_pass", no_pass)
    (tmp_path / "file").write_text("x")
    CliRunner().invoke(app, ["render", *FLAGS, "--out", "/proc/x"])  # (imports warmed up)
    for out, why in (("/proc/x/y", "cannot create the folder"), (tmp_path / "file", "is a file")):
        t0 = time.perf_counter()
        r = CliRunner().invoke(app, ["render", *FLAGS, "--out", str(out)])
        seconds = time.perf_counter() - t0
        assert r.exit_code == 2, r.output
        lines = r.stderr.strip().splitlines()
        assert lines == [lines[0]] and lines[0].startswith(f"mvpt: error: --out {out}: {why}")
        assert seconds < 1.0  # checked before the scene is loaded (0.2 s seen)
    # And from Python, with checkpoints: before any pass too.
    with pytest.raises(MvptError, match=r"--out /proc/x/y: cannot create"):
        api.render(_job(Path("/proc/x/y")), checkpoints=True)


def test_interrupted_then_resumed_equals_uninterrupted(uninterrupted, monkeypatch, tmp_path):
    assert uninterrupted.stats["passes"] == 8
    _stop_after(monkeypatch, 3)
    with _keep_threads():
        first = api.render(_job(tmp_path), checkpoints=True)
    assert first.interrupted and first.stats["passes"] == 3
    manifest = json.loads((tmp_path / "checkpoint" / "manifest.json").read_text())
    assert manifest["passes_done"] == 3 and manifest["seeds"] == {"seed": 0}
    assert manifest["versions"]["mvpt"] == mvpt.__version__
    # The previews are the images of the checkpoint's passes.
    assert all((tmp_path / "views" / f"{o.name}.png").is_file() for o in first.observers)
    monkeypatch.undo()
    with _keep_threads():
        resumed = api.render(_job(tmp_path, resume=str(tmp_path)), checkpoints=True)
    assert not resumed.interrupted and resumed.stats["checkpoints"]["resumed_passes"] == 3
    _same_images(resumed.images, uninterrupted.images)
    for key in ("passes", "pass_spp", "paths", "contributions", "spp"):
        assert resumed.stats[key] == uninterrupted.stats[key], key


def test_another_job_damaged_and_unwritable_checkpoints(monkeypatch, tmp_path):
    _stop_after(monkeypatch, 1)
    with _keep_threads():
        api.render(_job(tmp_path), checkpoints=True)
    monkeypatch.undo()
    with _keep_threads():
        for overrides, why in (
            ({"spp": 12}, "setting spp is 16 there, 12 here"),
            ({"resolution": (8, 8)}, "observer 'cam-r0c0' has width 16 there, 8 here"),
            ({"method": "independent"}, "setting method is multiview there, independent here"),
        ):
            with pytest.raises(MvptError, match="checkpoint is of another job: " + why):
                api.render(_job(tmp_path, resume=str(tmp_path), **overrides))
        folder = tmp_path / "checkpoint"
        data = next(folder.glob("sums-*.npz"))
        raw = data.read_bytes()
        data.write_bytes(raw[:-100])
        with pytest.raises(MvptError, match=r"--resume .*sums-.*\.npz is truncated"):
            api.render(_job(tmp_path, resume=str(tmp_path)))
        data.write_bytes(raw)

        # A full disk after the first checkpoint: one line, the first one kept.
        def full(*args, **kwargs):
            raise OSError(28, "No space left on device")

        out = tmp_path / "full"
        calls = {"n": 0}
        savez = np.savez

        def savez_once(*args, **kwargs):
            calls["n"] += 1
            return (savez if calls["n"] == 1 else full)(*args, **kwargs)

        monkeypatch.setattr(mvpt.integrators.sums.np, "savez", savez_once)
        with pytest.raises(MvptError) as e:
            api.render(_job(out), checkpoints=True)
    message = str(e.value)
    assert "\n" not in message and "No space left on device" in message
    assert "the last good checkpoint is kept" in message
    monkeypatch.undo()
    kept = PassSums.load(out / "checkpoint")
    assert kept.passes == (0,)
    assert [p.name for p in (out / "checkpoint").iterdir() if p.name.startswith(".")] == []


def _cli(out: Path, *extra: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    args = [sys.executable, "-m", "mvpt", "render", *FLAGS, "--out", str(out), *extra]
    return subprocess.Popen(args, env=env, stderr=subprocess.PIPE, text=True)


def _wait_for_checkpoint(process: subprocess.Popen, out: Path, passes: int = 1) -> None:
    manifest = out / "checkpoint" / "manifest.json"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and process.poll() is None:
        if manifest.is_file() and json.loads(manifest.read_text())["passes_done"] >= passes:
            return
        time.sleep(0.005)
    raise AssertionError(f"no checkpoint of {passes} passes (exit status {process.poll()})")


def test_killed_process_resumed_equals_uninterrupted(uninterrupted, tmp_path):
    process = _cli(tmp_path)
    _wait_for_checkpoint(process, tmp_path)
    process.kill()
    process.wait()
    done = json.loads((tmp_path / "checkpoint" / "manifest.json").read_text())["passes_done"]
    assert 1 <= done < 8, "killed after the render had finished: make its passes slower"
    # --resume OUT alone: the job from the checkpoint.
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run(
        [sys.executable, "-m", "mvpt", "render", "--resume", str(tmp_path), "-q"],
        env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert stats["checkpoints"]["resumed_passes"] == done and stats["passes"] == 8
    images = {n: read_exr(tmp_path / "views" / f"{n}.exr") for n in uninterrupted.images}
    _same_images(images, uninterrupted.images)


def test_ctrl_c_writes_a_checkpoint_and_the_images(tmp_path):
    process = _cli(tmp_path)
    _wait_for_checkpoint(process, tmp_path)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=300)
    if process.returncode == 0:
        pytest.skip("the render finished before Ctrl-C arrived")
    assert process.returncode == 130, err
    assert "interrupted after" in err and f"--resume {tmp_path}" in err
    stats = json.loads((tmp_path / "stats.json").read_text())
    manifest = json.loads((tmp_path / "checkpoint" / "manifest.json").read_text())
    assert manifest["passes_done"] == stats["passes"] < 8
    assert (tmp_path / "contact-sheet.png").is_file()


def test_job_key_names_what_differs(tmp_path):
    from mvpt.checkpoint import difference
    from mvpt.jobkey import plain, scene_key

    scene = tmp_path / "room.xml"
    (tmp_path / "mesh.ply").write_text("ply 1")
    scene.write_text('<scene version="3.0.0"><shape type="ply" filename="mesh.ply"/></scene>')
    old = plain(scene_key(str(scene), {"light": "2"}))
    assert difference(old, plain(scene_key(str(scene), {"light": "2"}))) is None
    assert difference(old, plain(scene_key(str(scene), {"light": "3"}))) == (
        "-D light is '2' there, '3' here"
    )
    (tmp_path / "mesh.ply").write_text("ply 2")
    assert difference(old, plain(scene_key(str(scene), {"light": "2"}))) == (
        "the scene's file mesh.ply changed since"
    )
    scene.write_text('<scene version="3.0.0"/>')
    assert difference(old, plain(scene_key(str(scene), {"light": "2"}))) == (
        "the scene file changed since"
    )


def test_job_key_of_import_options_and_imported_animations(tmp_path):
    """--animation and --envmap (its content too) are in the key, and an imported
    animation's hash is the same in every load: its tracks' functions count
    without their addresses (before, a glTF shot's checkpoint never resumed)."""
    from gltf_build import GltfBuilder, box

    from mvpt.checkpoint import difference
    from mvpt.jobkey import animation_key, plain, scene_key
    from mvpt.scene.loader import load_scene

    b = GltfBuilder()
    p, n, i = box()
    b.scene([b.node(name="box", mesh=b.mesh(p, i, n))])
    b.animation([(0, "translation", [0, 1], [[0, 0, 0], [0.5, 0, 0]], "LINEAR")], "slide")
    path = str(b.save(tmp_path / "shot.gltf"))
    first, second = (load_scene(path).animation for _ in range(2))
    assert first is not second and "at 0x" in repr(first)
    assert animation_key(first) == animation_key(second) is not None
    sky = tmp_path / "sky.exr"
    sky.write_bytes(b"one")
    old = plain(scene_key(path, {}, str(sky), "slide"))
    assert difference(old, plain(scene_key(path, {}, str(sky), "slide"))) is None
    assert difference(old, plain(scene_key(path, {}, str(sky), None))) == (
        "--animation is 'slide' there, None here"
    )
    sky.write_bytes(b"two")
    assert difference(old, plain(scene_key(path, {}, str(sky), "slide"))) == (
        "the environment map changed since"
    )
