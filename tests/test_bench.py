"""bench/: the Markdown of each results file is what its script writes from the JSON.

The figures themselves are measured by the scripts (``bench/run_all.py``); this only
checks that the formatting, shared in ``bench/common.py``, still reproduces them.
"""

import json
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "bench"
RESULTS = BENCH / "results"


@pytest.fixture(autouse=True, scope="module")
def bench_on_path():
    sys.path.insert(0, str(BENCH))
    yield
    sys.path.remove(str(BENCH))


@pytest.mark.parametrize(
    ("module", "stem"),
    [
        ("equal_time_report", "equal-time-llvm"),
        ("bench_motion", "motion-llvm"),
        ("bench_motion", "gltf-motion-llvm"),
        ("bench_motion", "gltf-motion-locked-llvm"),
        ("bench_speed", "speed-cornell-box-llvm"),
        ("bench_checkpoint", "checkpoint-llvm"),
        ("bench_workers", "workers-llvm"),
        ("bench_freeze_renderer", "freeze-renderer-llvm"),
    ],
)
def test_markdown_from_the_results_json(module, stem):
    json_path, md_path = RESULTS / f"{stem}.json", RESULTS / f"{stem}.md"
    if not json_path.is_file() or not md_path.is_file():
        pytest.skip(f"no {stem}.json/.md in bench/results")
    render_markdown = __import__(module).render_markdown
    assert render_markdown(json.loads(json_path.read_text())) == md_path.read_text()


def test_ratio_and_formatting():
    import math

    from common import fmt, pct, ratio

    assert ratio(2.0, 1.0) == 2.0 and ratio(1.0, 0.0) == math.inf and ratio(0.0, 0.0) is None
    assert (fmt(None), fmt(math.inf), fmt(1.234)) == ("n/a", "inf", "1.23")
    assert pct(0.1234) == "12.3 %"


def _method(speedup: float, seconds: float, stats: dict) -> dict:
    share = {"emitter": 0.5, "edge": 0.25, "sharp": 0.125, "other": 0.25}
    return {"speedup": speedup, "speedup_relmse": speedup / 2, "speedup_block": speedup / 4,
            "spp_mean": 16.0, "seconds": seconds, "stats": stats, "error_share": share}  # fmt: skip


def test_suite_row_and_markdown():
    """bench_suite's row: block-MSE speed-ups, error shares, and the multi-view kernels'
    cost per path against the independent method's less its side estimators."""
    from bench_suite import markdown, row

    ind_stats = {"paths": 1000, "seen_emission": {"seconds": 0.5}}
    mv_stats = {"paths": 100, "contributions_per_path": 2.0,
                "unshared_paths": {"seconds": 1.0, "paths": 100},
                "seconds_split": {"prefix": 0.5, "splat": 0.5}}  # fmt: skip
    summary = {
        "time": 2.0,
        "mitsuba_sampler": "multijitter",
        "pixel_share": {"emitter": 0.01, "edge": 0.5, "sharp": 0.0, "other": 0.49},
        "methods": {
            "path": _method(1.0, 2.0, {}),
            "independent": _method(3.0, 2.0, ind_stats),
            "multiview": _method(8.0, 2.0, mv_stats),
        },
    }
    r = row(summary, "box", "stereo:0.1", 16)
    mv = r["multiview"]
    assert (mv["speedup_block"], r["independent"]["speedup_block"]) == (2.0, 0.75)
    assert mv["cost_per_path"] == pytest.approx(10.0)  # (2 / 100) / (2 / 1000)
    assert mv["cost_per_traced_path"] == pytest.approx(5.0)  # (2 / (100 + 100)) / (2 / 1000)
    assert mv["kernel_cost_per_path"] == pytest.approx(6.666667)  # (1 / 100) / (1.5 / 1000)
    assert r["path"]["error_share"]["emitter"] == 0.5 and mv["error_share"]["sharp"] == 0.125
    assert "multiview-adaptive" not in r
    info = {"cpu_count": 2, "drjit_threads": 2, "platform": "Linux", "python": "3.11",
            "mitsuba": "3.9.1", "drjit": "1.5.0"}  # fmt: skip
    md = markdown([r], info)
    head, rule, line = md.splitlines()[4:7]
    assert head.count("|") == rule.count("|") == line.count("|")
    assert "block MSE ind / mv / ad" in head and "mv kernel cost/path" in head
    assert "| 0.75 / 2.00 / n/a |" in line and "| 10.00 | 5.00 | 6.67 |" in line
    assert "| 2 | no | 3.00 / 1.50 |" in line  # S, reference noise, independent
    assert "| 1 / 50 / 0 | 50 / 25 / 12 | 50 / 25 / 12 |" in line
    assert "| 2.67 [2.67-2.67] / 2.67 [2.67-2.67] |" in line  # mv over independent
    # With repeats: the ratio of the mean errors, and the range of each repeat's ratio.
    for name, ups in (("independent", (2.0, 4.0)), ("multiview", (8.0, 6.0))):
        summary["methods"][name]["repeat_speedups"] = [
            {"speedup": u, "speedup_relmse": u / 2} for u in ups
        ]
    over = row(summary, "box", "stereo:0.1", 16)["mv_over_independent"]
    assert over["speedup"] == pytest.approx(8 / 3) and over["repeats"] == 2
    assert over["speedup_range"] == pytest.approx([1.5, 4.0])
    assert "speedup_seeds" not in over
    # With the errors from the repeats' spread: their ratio too, in its own column.
    for name, up in (("independent", 2.0), ("multiview", 5.0)):
        summary["methods"][name]["seeds"] = {"speedup": up, "speedup_relmse": up * 3}
    r = row(summary, "box", "stereo:0.1", 16)
    assert r["mv_over_independent"]["speedup_seeds"] == pytest.approx(2.5)
    assert r["mv_over_independent"]["speedup_relmse_seeds"] == pytest.approx(2.5)
    assert "mv over ind, no reference" in markdown([r], info).splitlines()[4]
    assert "| 2.50 / 2.50 |" in markdown([r], info).splitlines()[6]


def test_suite_markdown_of_older_rows():
    """Rows written before the block MSE and the error shares still format (as n/a)."""
    from bench_suite import markdown

    path = RESULTS / "suite-grid64" / "suite-llvm.json"
    if not path.is_file():
        pytest.skip("no bench/results/suite-grid64/suite-llvm.json")
    data = json.loads(path.read_text())
    md = markdown(data["rows"], data["machine"])
    assert md.count("\n| ") == len(data["rows"]) + 1 and "n/a / n/a / n/a" in md
