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
        ("bench_speed", "speed-cornell-box-llvm"),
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
