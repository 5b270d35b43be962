"""Passes on Ray workers (mvpt.workers): one Ray instance of two local workers
shared by the module's tests (starting one costs seconds on two cores)."""

from __future__ import annotations

import functools
import gc
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from mcstats import compare_views

import mvpt.integrators.sums
from mvpt import api
from mvpt.checkpoint import Checkpoints
from mvpt.errors import MvptError
from mvpt.integrators import render_job
from mvpt.integrators.sums import PassRecord, PassSums
from mvpt.io import read_exr
from mvpt.job import Job, RenderSettings
from mvpt.workers import cluster, scene_files
from mvpt.workers.driver import Pool, Workers
from mvpt.workers.scheduler import Done, InOrder, PassTask, Scheduler
from mvpt.workers.transit import InTransit

# Measures time (or starts processes): run alone, not beside other tests (make test).
pytestmark = pytest.mark.timing

ray = pytest.importorskip("ray")
# The stand-in workers below travel by value (the workers cannot import this file).
ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])


@pytest.fixture(scope="module")
def ray_cluster():
    """Two workers of one thread, on an instance of twice their CPUs: the
    next test's workers need not wait for a killed worker's to be released."""
    c = cluster.start(workers=4, threads=1, address=None)
    c.placements = c.placements[:2]
    yield c
    c.stop()


def test_in_order_releases_each_id_once_in_order():
    order = InOrder(first=3)
    assert order.add(4, "b") == []
    assert order.add(3, "a") == [(3, "a"), (4, "b")]
    assert order.add(4, "again") == []  # merged already: dropped
    assert order.add(6, "d") == []
    assert order.add(6, "twice") == []  # waiting already: dropped
    assert order.add(5, "c") == [(5, "c"), (6, "d")]
    assert order.next == 7 and not order.waiting


def test_constant_arrays_travel_as_one_value():
    arrays = {
        "half0/data": np.arange(6, dtype=np.float32),
        "half1/data": np.zeros(6, np.float32),
        "sample_map/total": np.full(3, 4.0),
        "odd": np.array([np.nan, np.nan], np.float32),
    }
    sums = PassSums(arrays, {"half0/spp": 4}, (PassRecord(3, 4, 0.5),), {"a": 1})
    sent = InTransit.of(sums)
    assert set(sent.sums.arrays) == {"half0/data", "odd"} and sent.nbytes == 6 * 4 + 2 * 4
    back = sent.unpacked()
    assert back.layout == sums.layout and back.passes == (3,) and back.state == {"a": 1}
    for k, a in arrays.items():
        np.testing.assert_array_equal(back.arrays[k], a)


class StandIn:
    """A pass that takes ``seconds`` and returns its id squared (the
    scheduler's faults without a render)."""

    def __init__(self, seconds: float):
        self.seconds = seconds

    def pid(self) -> int:
        return os.getpid()

    def run(self, task: PassTask) -> Done:
        time.sleep(self.seconds)
        return Done(os.getpid(), self.seconds, task.index**2)


class Planned:
    """n passes known up front."""

    def __init__(self, n: int):
        self.n, self.started, self.merged = n, 0, []

    def next_task(self):
        if self.started == self.n:
            return None
        self.started += 1
        return PassTask(self.started - 1, 1)

    def done(self) -> bool:
        return self.started == self.n

    def remaining(self) -> int:
        return self.n - self.started

    def halted(self) -> bool:
        return False

    def merge(self, task, done):
        self.merged.append((task.index, done.result))

    def settle(self):
        pass


def _pid_once_restarted(actor, seconds: float = 20.0) -> int:
    end = time.perf_counter() + seconds
    while True:
        try:
            return ray.get(actor.pid.remote())
        except ray.exceptions.ActorUnavailableError:
            if time.perf_counter() > end:
                raise
            time.sleep(0.1)


def test_killed_worker_loses_only_its_passes(ray_cluster):
    remote = ray.remote(num_cpus=1, max_restarts=-1, max_task_retries=0)(StandIn)
    actors = [remote.remote(0.1) for _ in range(2)]
    victim = ray.get(actors[0].pid.remote())
    ray.get(actors[1].pid.remote())
    lines = []
    scheduler = Scheduler(actors, lambda i: remote.remote(0.1), depth=2, notify=lines.append)
    planner = Planned(10)
    # Worker 0 is in its second pass at 0.15 s.
    threading.Timer(0.15, os.kill, (victim, signal.SIGKILL)).start()
    stats = scheduler.run(planner)
    assert planner.merged == [(i, i * i) for i in range(10)]
    assert stats.passes == 10 and stats.worker_deaths == 1
    assert 1 <= stats.passes_rerun <= 2  # the pass it ran and the one queued there
    assert len(lines) == 1 and f"worker 0 (pid {victim}) died" in lines[0]
    assert _pid_once_restarted(actors[0]) != victim  # restarted by Ray
    for a in actors:
        ray.kill(a, no_restart=True)


# -- renders ------------------------------------------------------------------------


def _job(**overrides) -> Job:
    base = dict(scene="cornell-box", rig="stereo:0.065", resolution="16x16", workers=2)
    base.update(overrides)
    names = ("spp", "pass_spp", "seed", "time", "adaptive")
    settings = {k: base.pop(k) for k in names if k in base}
    return Job().with_overrides(**base, quiet=True, **settings)


def _render(job: Job, shared=None, on_merged=None):
    """(images, stats) of ``job`` in this process, or on the shared Ray
    instance's workers; ``on_merged(pool)`` after each pass merged."""
    # The scenes of earlier renders freed first: with those of several left in
    # cycles, Dr.Jit 1.5 emitted a callable twice into one kernel in 3 of 4 runs
    # of this module (LLVM: "invalid redefinition of function"; none in 4 since).
    gc.collect()
    settings, _, loaded, animation, observers = api._load(job)
    if shared is None:
        return render_job(loaded.scene, observers, settings, animation=animation)
    with Pool(Workers.of_job(job), settings, observers, cluster=shared) as pool:
        hook = (lambda: on_merged(pool)) if on_merged else None
        return render_job(
            loaded.scene, observers, pool.settings, animation=animation,
            run_passes=functools.partial(pool.run, on_merged=hook),
        )  # fmt: skip


def _assert_same(images, reference):
    for name, image in reference.items():
        np.testing.assert_allclose(images[name], image, rtol=1e-5, atol=1e-6, err_msg=name)


def test_two_workers_equal_one_process(ray_cluster):
    job = _job(spp=8, pass_spp=2)
    images, stats = _render(job, ray_cluster)
    reference, ref_stats = _render(job)
    _assert_same(images, reference)
    assert stats["pass_spp"] == ref_stats["pass_spp"] == [2, 2, 2, 2]
    assert stats["paths"] == ref_stats["paths"]
    w = stats["workers"]
    assert w["workers"] == 2 and w["threads_per_worker"] == 1 and w["passes"] == 4
    assert w["worker_deaths"] == 0 and 0 < w["received_bytes"] < w["sums_bytes"]


def test_killed_worker_render_finishes_with_every_pass_once(ray_cluster):
    """A worker killed by its pid after the first pass is merged (it has passes
    in flight): those run again, the render has the spp asked and equals one
    process's (the passes are the same, whoever renders them)."""
    job = _job(spp=16, pass_spp=2, resolution="32x32")
    killed = []

    def kill(pool):
        if not killed:
            killed.append(pool.ready()[0]["pid"])
            os.kill(killed[0], signal.SIGKILL)

    images, stats = _render(job, ray_cluster, on_merged=kill)
    w = stats["workers"]
    assert w["worker_deaths"] == 1 and w["passes_rerun"] >= 1
    assert stats["pass_spp"] == [2] * 8 and w["passes"] == 8
    assert all(spp == 16 for spp in stats["spp"].values())
    _assert_same(images, _render(job)[0])


def test_motion_passes_on_workers_equal_one_process(ray_cluster):
    """An animation: each pass's time steps stay inside the pass, on a worker."""
    job = _job(scene="cornell-moving-cubes", rig="frames:2:24", spp=8, pass_spp=2)
    images, stats = _render(job, ray_cluster)
    reference, ref_stats = _render(job)
    assert stats["time_steps_per_pass"] == ref_stats["time_steps_per_pass"] > 1
    assert stats["pass_spp"] == ref_stats["pass_spp"] and stats["workers"]["passes"] == 4
    _assert_same(images, reference)


def test_scene_folder_travels_with_the_job(ray_cluster, tmp_path):
    """On a cluster the workers load the scene from their node's copy of its
    folder (the object store's): here the original is gone before they load
    it, and the render equals one process's; the output folder stays home."""
    folder = tmp_path / "tire"
    shutil.copytree(Path(__file__).parent / "scenes" / "tire-small", folder)
    (folder / "out").mkdir()
    (folder / "out" / "big.exr").write_bytes(b"x" * 1000)
    sky = tmp_path / "sky.exr"  # (an environment map from elsewhere travels too)
    sky.write_bytes(b"sky")
    with_sky = scene_files.pack(str(folder / "scene.xml"), (folder / "out",), (str(sky),))
    with zipfile.ZipFile(io.BytesIO(with_sky.data)) as zf:
        names = zf.namelist()
    assert "scene.xml" in names and not any(n.startswith("out/") for n in names)
    assert any(n.startswith("meshes/") for n in names)
    copy = scene_files.unpack(with_sky, str(tmp_path / "node"))
    assert Path(scene_files.extra_path(with_sky, copy, str(sky))).read_bytes() == b"sky"
    packed = scene_files.pack(str(folder / "scene.xml"), (folder / "out",))  # as the pool's

    job = _job(scene=str(folder / "scene.xml"), rig="stereo:0.1", spp=4, pass_spp=2)
    job.out = str(folder / "out")
    reference, _ = _render(job)
    settings, _, loaded, animation, observers = api._load(job)
    spec = replace(Workers.of_job(job), address="a cluster")  # ships the folder
    with Pool(spec, settings, observers, cluster=ray_cluster) as pool:
        shutil.rmtree(folder)
        images, stats = render_job(
            loaded.scene, observers, pool.settings, animation=animation, run_passes=pool.run
        )
        homes = {Path(w["scene"]).parent for w in pool.ready()}
    assert homes == {Path(tempfile.gettempdir()) / "mvpt-scenes" / packed.digest}
    _assert_same(images, reference)


def _shared(monkeypatch, ray_cluster) -> None:
    """mvpt.api.render's workers on the shared instance (standing in for the
    one it would start)."""
    from mvpt.workers import driver

    monkeypatch.setattr(driver.ray_cluster, "start", lambda *a, **k: ray_cluster)
    monkeypatch.setattr(ray_cluster, "stop", lambda: None)


def test_time_budget_on_workers_through_the_api(ray_cluster, monkeypatch):
    """Time mode dispatches passes until the budget."""
    _shared(monkeypatch, ray_cluster)
    result = api.render(_job(time=1.5), progress=False)
    s, w = result.stats, result.stats["workers"]
    assert w["passes"] == s["passes"] >= 3 and w["worker_deaths"] == 0
    assert all(spp == sum(s["pass_spp"]) for spp in s["spp"].values())
    assert w["pass_loop_seconds"] < 1.5 + 1.0


def test_adaptive_render_on_two_workers_equals_one_process(ray_cluster):
    """The pilots on both workers, then each pass with the driver's map."""
    job = _job(adaptive=True, spp=16)
    images, stats = _render(job, ray_cluster)
    reference, ref_stats = _render(job)
    _assert_same(images, reference)
    assert stats["pass_spp"] == ref_stats["pass_spp"] == [4, 4, 4, 4]
    assert stats["spp"] == ref_stats["spp"] and stats["paths"] == ref_stats["paths"]
    for name, spp in ref_stats["_maps"]["samples"].items():
        assert np.array_equal(stats["_maps"]["samples"][name], spp), name
        assert spp.min() < spp.max()  # (the map adapted)
    errors = stats["adaptive_sampling"]["errors_per_pass"]
    np.testing.assert_allclose(errors, ref_stats["adaptive_sampling"]["errors_per_pass"], rtol=1e-5)
    assert stats["workers"]["passes"] == 4 and stats["workers"]["worker_deaths"] == 0


def test_full_disk_on_workers_stops_in_one_line_keeping_the_checkpoint(
    ray_cluster, monkeypatch, tmp_path
):
    _shared(monkeypatch, ray_cluster)
    savez, calls = np.savez, []

    def full_after_one(*args, **kwargs):
        calls.append(1)
        if len(calls) > 1:
            raise OSError(28, "No space left on device")
        return savez(*args, **kwargs)

    monkeypatch.setattr(mvpt.integrators.sums.np, "savez", full_after_one)
    with pytest.raises(MvptError) as e:
        api.render(_job(spp=8, out=str(tmp_path)), progress=False, checkpoints=True)
    message = str(e.value)
    assert "\n" not in message and "No space left on device" in message
    assert "the last good checkpoint is kept" in message
    monkeypatch.undo()
    kept = PassSums.load(tmp_path / "checkpoint").passes  # the first batch merged
    assert kept == tuple(range(len(kept))) and 1 <= len(kept) < 4


def test_ctrl_c_on_workers_checkpoints_then_resumes(ray_cluster, monkeypatch, tmp_path):
    """Ctrl-C (a real SIGINT, once two passes are merged): no pass is
    started, a checkpoint of the passes merged and the images, the render
    stops; resumed on workers (the checkpoint's pass size), it equals one
    process's uninterrupted render."""
    _shared(monkeypatch, ray_cluster)
    job = _job(spp=16, out=str(tmp_path))  # passes of 16 / (4 x 2 workers) = 2
    after_pass = Checkpoints.after_pass

    def ctrl_c(self, renderer):
        if len(renderer.records) >= 2 and not self.stop_requested:
            os.kill(os.getpid(), signal.SIGINT)
        return after_pass(self, renderer)

    monkeypatch.setattr(Checkpoints, "after_pass", ctrl_c)
    first = api.render(job, progress=False, checkpoints=True)
    done = first.stats["passes"]
    assert first.interrupted and 2 <= done < 8
    manifest = json.loads((tmp_path / "checkpoint" / "manifest.json").read_text())
    assert manifest["passes_done"] == done and manifest["job"]["settings"]["pass_spp"] == 2
    monkeypatch.setattr(Checkpoints, "after_pass", after_pass)
    resumed = api.render(job.with_overrides(resume=str(tmp_path)), progress=False, checkpoints=True)
    assert resumed.stats["checkpoints"]["resumed_passes"] == done
    assert resumed.stats["pass_spp"] == [2] * 8 and resumed.stats["workers"]["passes"] == 8 - done
    _assert_same(resumed.images, _render(job.with_overrides(pass_spp=2))[0])


def test_adaptive_on_workers_checkpoints_then_resumes(ray_cluster, monkeypatch, tmp_path):
    """Ctrl-C once an adaptive pass is merged, resumed on workers: the passes
    after go on from the checkpoint's halves, as one process's uninterrupted."""
    _shared(monkeypatch, ray_cluster)
    job = _job(adaptive=True, spp=20, out=str(tmp_path))  # 5 passes of 4
    after_pass = Checkpoints.after_pass

    def ctrl_c(self, renderer):
        if len(renderer.records) >= 3 and not self.stop_requested:
            os.kill(os.getpid(), signal.SIGINT)
        return after_pass(self, renderer)

    monkeypatch.setattr(Checkpoints, "after_pass", ctrl_c)
    first = api.render(job, progress=False, checkpoints=True)
    done = first.stats["passes"]
    assert first.interrupted and 3 <= done < 5
    monkeypatch.setattr(Checkpoints, "after_pass", after_pass)
    resumed = api.render(job.with_overrides(resume=str(tmp_path)), progress=False, checkpoints=True)
    assert resumed.stats["workers"]["passes"] == 5 - done
    reference, ref_stats = _render(_job(adaptive=True, spp=20))
    _assert_same(resumed.images, reference)
    errors = resumed.stats["adaptive_sampling"]["errors_per_pass"]
    np.testing.assert_allclose(errors, ref_stats["adaptive_sampling"]["errors_per_pass"], rtol=1e-5)


RUNS = 6


@pytest.mark.slow
def test_killed_worker_render_is_unbiased(ray_cluster):
    """R renders on two workers, in each a worker killed after the first pass
    is merged, against R independent one-process renders at 4x the spp (the
    independent method, the paths' own estimate of the emission seen
    directly, the sampler's first-vertex samples): view means within 4.5
    sigma, 4x4 block means' chi2/dof under its limit."""
    runs, reference = [], []
    for r in range(RUNS):
        killed = []

        def kill(pool, killed=killed):
            if not killed:
                killed.append(pool.ready()[0]["pid"])
                os.kill(killed[0], signal.SIGKILL)

        job = _job(spp=8, pass_spp=1, seed=r, resolution="32x32")
        images, stats = _render(job, ray_cluster, on_merged=kill)
        assert stats["workers"]["worker_deaths"] == 1 and stats["workers"]["passes"] == 8
        assert all(spp == 8 for spp in stats["spp"].values())
        runs.append(images)
        settings = RenderSettings(
            method="independent", spp=32, seed=1000 + r, seen_emission=0.0, vertex_strata=False
        )
        settings, _, loaded, _, observers = api._load(job.with_overrides(settings=settings))
        reference.append(render_job(loaded.scene, observers, settings)[0])
    z_view, chi2, limit = compare_views(
        [np.stack([run[name] for run in runs]) for name in runs[0]],
        [np.stack([run[name] for run in reference]) for name in runs[0]],
        RUNS,
    )
    print(f"killed workers: z {z_view:.2f}, chi2/dof {chi2:.2f} < {limit:.2f}")
    assert z_view < 4.5, f"a view mean is off by {z_view:.1f} sigma"
    assert chi2 < limit, f"4x4 block means: chi2/dof {chi2:.2f} >= {limit:.2f}"


@pytest.mark.slow
def test_cli_workers_driver_killed_then_resumed(ray_cluster, tmp_path):
    """mvpt render on two workers of a cluster (the shared instance, joined by
    its address): the driver killed (SIGKILL) after a checkpoint loses only
    the passes since; --resume OUT alone goes on on two workers and equals one
    process's render; nothing of Ray's on the terminal."""
    address = ray.get_runtime_context().gcs_address
    flags = ["--scene", "cornell-box", "--rig", "stereo:0.065", "--resolution", "64x64"]
    flags += ["--spp", "32", "--workers", "2", "--threads", "1", "--ray-address", address]
    flags += ["-q", "--out", str(tmp_path)]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    command = [sys.executable, "-m", "mvpt", "render"]
    p = subprocess.Popen([*command, *flags], env=env, stderr=subprocess.PIPE, text=True)
    manifest = tmp_path / "checkpoint" / "manifest.json"
    deadline = time.monotonic() + 120
    while p.poll() is None and time.monotonic() < deadline:
        if manifest.is_file() and json.loads(manifest.read_text())["passes_done"] >= 2:
            break
        time.sleep(0.005)
    p.kill()
    _, err = p.communicate()
    assert err == "", err
    done = json.loads(manifest.read_text())["passes_done"]
    assert 2 <= done < 8, "killed after the render had finished: make its passes slower"
    r = subprocess.run(
        [*command, "--resume", str(tmp_path), "-q"],
        env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert r.stdout.startswith(f"wrote 2 views to {tmp_path}") and r.stdout.count("\n") == 1
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert stats["checkpoints"]["resumed_passes"] == done and stats["pass_spp"] == [4] * 8
    assert stats["workers"]["workers"] == 2 and stats["workers"]["passes"] == 8 - done
    reference, _ = _render(_job(resolution="64x64", spp=32, pass_spp=4))
    images = {n: read_exr(tmp_path / "views" / f"{n}.exr") for n in reference}
    _assert_same(images, reference)
