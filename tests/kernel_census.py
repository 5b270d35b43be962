"""A census of the kernels each test compiles (``MVPT_KERNEL_CENSUS=FILE pytest``).

Off unless the variable names a file: then every test runs inside a
:func:`mvpt.kernels.kernel_log` and, at the end of the session, FILE gets one
JSON record per compiled kernel (not an in-memory hit): the test, its hash, its
operation count, its compile milliseconds, whether it came from the disk
cache, and a *shape* hash of its IR with every number taken out, so that
kernels which differ only in a literal share a shape.
``bench/census_report.py FILE`` summarises it.
"""

from __future__ import annotations

import hashlib
import json
import os
import re

import pytest

from mvpt.kernels import compile_ms, in_memory, kernel_log

CENSUS = os.environ.get("MVPT_KERNEL_CENSUS")

#: Hashes in names (the kernel's, its callables'), then numbers: hex and
#: decimal literals and the numbered registers.
_HASH = re.compile(r"[0-9a-f]{16,}")
_NUMBER = re.compile(r"0x[0-9a-fA-F]+|\d+(\.\d+)?([eE][-+]?\d+)?")

_records: list[dict] = []


def ir_shape(ir: str) -> str:
    """A hash of the IR with its numbers replaced (kernels alike but for literals)."""
    return hashlib.blake2b(_NUMBER.sub("#", _HASH.sub("H", ir)).encode(), digest_size=8).hexdigest()


@pytest.fixture(autouse=True)
def _kernel_census(request):
    if not CENSUS:
        yield
        return
    with kernel_log(keep_ir=True) as log:
        yield
    for entry in log.entries:
        if in_memory(entry):
            continue
        _records.append(
            {
                "test": request.node.nodeid,
                "hash": str(entry.get("hash", "")),
                "ops": int(entry.get("operation_count", 0)),
                "ms": compile_ms(entry),
                "disk": bool(entry.get("cache_disk")),
                "shape": ir_shape(entry.get("ir", "")),
            }
        )


def pytest_sessionfinish(session):
    if CENSUS:
        with open(CENSUS, "w") as out:
            json.dump(_records, out)
