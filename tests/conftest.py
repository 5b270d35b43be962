"""Test set-up: select the Dr.Jit backend once ($MVPT_BACKEND, default llvm).

$MVPT_THREADS, where set, is Dr.Jit's thread count (MVPT_THREADS=1 runs the
tests on one core)."""

import os

import pytest

from mvpt.backend import set_backend

VARIANT = set_backend()

if os.environ.get("MVPT_THREADS"):
    import drjit

    drjit.set_thread_count(int(os.environ["MVPT_THREADS"]))


@pytest.fixture(scope="session")
def variant() -> str:
    return VARIANT
