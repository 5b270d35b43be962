"""Test set-up: select the Dr.Jit backend once ($MVPT_BACKEND, default llvm)."""

import pytest

from mvpt.backend import set_backend

VARIANT = set_backend()


@pytest.fixture(scope="session")
def variant() -> str:
    return VARIANT
