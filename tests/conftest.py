"""Test set-up: select the Dr.Jit backend once ($MVPT_BACKEND, default llvm).

$MVPT_THREADS, where set, is Dr.Jit's thread count (MVPT_THREADS=1 runs the
tests on one core)."""

import os

import pytest

from mvpt.backend import set_backend

VARIANT = set_backend()

pytest_plugins = ["kernel_census"]

if os.environ.get("MVPT_THREADS"):
    import drjit

    drjit.set_thread_count(int(os.environ["MVPT_THREADS"]))


@pytest.fixture(scope="session")
def variant() -> str:
    return VARIANT


@pytest.fixture(autouse=True)
def _thread_count_restored():
    """A test that renders with --threads N leaves Dr.Jit's thread count at N; put it
    back, or a later test's EXR read or write in Mitsuba waits forever at 1 thread."""
    import drjit

    threads = drjit.thread_count()
    yield
    if drjit.thread_count() != threads:
        drjit.set_thread_count(threads)


@pytest.fixture(autouse=True, scope="module")
def _module_scenes_freed():
    """A test module's scenes freed when it ends (tests/scenes.py, scene_cache)."""
    import gc

    from scenes import SCENE_CACHES

    yield
    for cached in SCENE_CACHES:
        cached.cache_clear()
    gc.collect()
