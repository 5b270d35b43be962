"""The kernel census (tests/kernel_census.py, bench/census_report.py): shapes
tell kernels that differ only in a literal, and the summary counts them."""

import sys
from pathlib import Path

import drjit as dr
import mitsuba as mi
from kernel_census import ir_shape

from mvpt.kernels import kernel_log

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))
from census_report import aggregates, summarise  # noqa: E402


def _ir(scale: float, op) -> str:
    with kernel_log(keep_ir=True) as log:
        x = op(dr.arange(mi.Float, 1000), mi.Float(scale))
        dr.eval(x)
    return [e for e in log.entries if e["operation_count"] > 2][-1]["ir"]


def test_a_literal_changes_the_kernel_not_its_shape():
    a, b = _ir(3.5, lambda x, s: x * s + 1), _ir(7.25, lambda x, s: x * s + 1)
    c = _ir(3.5, lambda x, s: dr.sqrt(x) * s + 1)
    assert a != b  # two kernels (hashes in their names, the literal)
    assert ir_shape(a) == ir_shape(b)
    assert ir_shape(a) != ir_shape(c)


def test_the_summary_counts_repeated_shapes():
    records = [
        {"test": "tests/test_a.py::t1", "hash": "h1", "ops": 10, "ms": 1000.0, "disk": False,
         "shape": "s1"},
        {"test": "tests/test_a.py::t2", "hash": "h2", "ops": 10, "ms": 3000.0, "disk": False,
         "shape": "s1"},
        {"test": "tests/test_b.py::t1", "hash": "h3", "ops": 5, "ms": 500.0, "disk": False,
         "shape": "s2"},
        {"test": "tests/test_b.py::t2", "hash": "h4", "ops": 5, "ms": 9.0, "disk": True,
         "shape": "s3"},
    ]  # fmt: skip
    text = summarise(records)
    assert "3 compiled (4.5 s)" in text
    assert "| s1 | 2 | 10 | 4.0 |" in text  # two variants of one shape
    assert "beyond their first variant: 1.0." in text  # 4.0 s less the dearer one
    agg = aggregates(records)
    assert agg["per_file"]["tests/test_a.py"] == {"kernels": 2, "compile_seconds": 4.0}
    assert list(agg["per_file"]) == ["tests/test_a.py", "tests/test_b.py"]
