"""Pass sums (mvpt.integrators.sums): merging, files, and the renderer's side:
a render resumed from its sums equals the uninterrupted one (bit for bit with
one thread), passes rendered alone and merged equal one process to float
tolerance."""

from contextlib import contextmanager

import drjit as dr
import numpy as np
import pytest

from mvpt import api
from mvpt.errors import MvptError
from mvpt.integrators.renderer import Renderer
from mvpt.integrators.sums import PassRecord, PassSums
from mvpt.job import Job


def _sums(index: int, value: float) -> PassSums:
    arrays = {"half0/data": np.full(6, value, np.float32), "half0/total": np.ones(2, np.uint32)}
    return PassSums(arrays, {"half0/spp": 2, "seconds": 0.5}, (PassRecord(index, 2, 0.5),))


def test_merge_sums_and_refuses_a_pass_twice():
    m = _sums(0, 1.0).merged(_sums(1, 2.0))
    assert m.passes == (0, 1)
    assert np.array_equal(m.arrays["half0/data"], np.full(6, 3.0, np.float32))
    assert m.counters == {"half0/spp": 4, "seconds": 1.0}
    assert m.nbytes == 6 * 4 + 2 * 4
    with pytest.raises(MvptError, match="pass 1 would be counted twice"):
        m.merged(_sums(1, 1.0))
    other = PassSums({"half0/data": np.zeros(5, np.float32)}, {})
    with pytest.raises(MvptError, match="another render layout"):
        m.merged(other)


def test_save_load_and_damaged_files(tmp_path):
    s = _sums(0, 1.5).merged(_sums(1, 0.25))
    s.save(tmp_path / "c", extra={"job_hash": "abc"})
    back = PassSums.load(tmp_path / "c")
    assert back.passes == s.passes and back.counters == s.counters
    assert all(np.array_equal(back.arrays[k], s.arrays[k]) for k in s.arrays)
    assert PassSums.read_manifest(tmp_path / "c")["job_hash"] == "abc"
    # A second save replaces the data file: one left.
    s.save(tmp_path / "c")
    assert len(list((tmp_path / "c").glob("sums-*.npz"))) == 1
    data = next((tmp_path / "c").glob("sums-*.npz"))
    raw = data.read_bytes()
    data.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(MvptError, match="truncated"):
        PassSums.load(tmp_path / "c")
    data.write_bytes(raw[:-1] + bytes([raw[-1] ^ 1]))
    with pytest.raises(MvptError, match="SHA-256"):
        PassSums.load(tmp_path / "c")
    (tmp_path / "c" / "manifest.json").write_text('{"format": 1, "da')
    with pytest.raises(MvptError, match="damaged"):
        PassSums.load(tmp_path / "c")


@contextmanager
def _threads(n: int):
    old = dr.thread_count()
    dr.set_thread_count(n)
    try:
        yield
    finally:
        dr.set_thread_count(old)


def _renderer_factory(**overrides):
    job = Job(scene="cornell-box", rig="grid:2x2:0.1", resolution=(16, 16))
    job = job.with_overrides(**{"spp": 8, "pass_spp": 2, "quiet": True, **overrides})
    settings, _, loaded, _, observers = api._load(job)

    def make() -> Renderer:
        r = Renderer(loaded.scene, observers, settings, None, False, False)
        r.set_motion(None)
        return r

    return make


def test_resumed_render_equals_uninterrupted_bit_for_bit_with_one_thread(tmp_path):
    make = _renderer_factory()
    with _threads(1):
        a = make()
        a.run(False)
        images, stats = a.finish()
        assert stats["pass_spp"] == [2, 2, 2, 2]
        b = make()
        for done in b.passes(False):
            if done == 2:
                break
        b.sums().save(tmp_path / "s")
        c = make()
        c.add_sums(PassSums.load(tmp_path / "s"))
        c.run(False)
        resumed, rstats = c.finish()
    for name, image in images.items():
        assert np.array_equal(image, resumed[name]), name
    for key in ("paths", "contributions", "spp", "pass_spp", "passes"):
        assert rstats[key] == stats[key], key


def test_passes_rendered_alone_and_merged_equal_one_process():
    make = _renderer_factory()
    a = make()
    a.run(False)
    images, stats = a.finish()
    plan = stats["pass_spp"]
    worker = make()
    parts = [worker.render_pass_sums(p, n, before=plan[:p]) for p, n in enumerate(plan)]
    assert worker.sums().passes == ()  # its own merged state as it was
    merged = parts[0]
    for part in parts[1:]:
        merged = merged.merged(part)
    driver = make()
    driver.add_sums(merged)
    with pytest.raises(MvptError, match="merged in already"):
        driver.add_sums(parts[1])
    merged_images, merged_stats = driver.finish()
    for name, image in images.items():
        np.testing.assert_allclose(merged_images[name], image, rtol=1e-5, atol=1e-6)
    for key in ("paths", "contributions", "spp", "pass_spp"):
        assert merged_stats[key] == stats[key], key
    # A renderer that merged passes 0 and 1 starts pass 2 where they ended.
    follower = make()
    follower.add_sums(parts[0].merged(parts[1]))
    with _threads(1):
        again = follower.render_pass_sums(2, plan[2])
        alone = make().render_pass_sums(2, plan[2], before=plan[:2])
    assert all(np.array_equal(again.arrays[k], alone.arrays[k]) for k in again.arrays)


def test_adaptive_passes_rendered_alone_with_the_drivers_maps_equal_one_process():
    """What the Ray driver does: each adaptive pass after the pilots rendered
    alone with the map and counters of the merged halves (Renderer.adaptive_map)."""
    make = _renderer_factory(adaptive=True, spp=16)
    a = make()
    a.run(False)
    images, stats = a.finish()
    plan = stats["pass_spp"]
    assert len(plan) == 4
    worker, driver = make(), make()
    with pytest.raises(MvptError, match="needs its sample map"):
        worker.render_pass_sums(2, plan[2], before=plan[:2])
    for p, n in enumerate(plan):
        given = driver.adaptive_map(p) if p >= 2 else None
        driver.add_sums(worker.render_pass_sums(p, n, before=plan[:p], adaptive_map=given))
        driver.measure_error()
    merged, mstats = driver.finish()
    for name, image in images.items():
        np.testing.assert_allclose(merged[name], image, rtol=1e-5, atol=1e-6)
    for name, spp in stats["_maps"]["samples"].items():
        assert np.array_equal(mstats["_maps"]["samples"][name], spp), name
    errors = mstats["adaptive_sampling"]["errors_per_pass"]
    np.testing.assert_allclose(errors, stats["adaptive_sampling"]["errors_per_pass"], rtol=1e-5)
    assert len(errors) == 3 and mstats["spp"] == stats["spp"] and mstats["paths"] == stats["paths"]
