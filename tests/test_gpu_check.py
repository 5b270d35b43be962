"""bench/gpu_check.sh where there is no GPU: the CUDA steps are skipped with a
line saying so, the LLVM steps run in their reduced form and the results file
is written (about 15 s).  A fake nvidia-smi on PATH and no visible CUDA device
take the script down its second skip branch, Mitsuba's cuda variant failing
to initialise, on any machine."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

# Measures time (or starts processes): run alone, not beside other tests (make test).
pytestmark = pytest.mark.timing

SCRIPT = Path(__file__).resolve().parent.parent / "bench" / "gpu_check.sh"


def _run(*args, env=None, timeout=120):
    return subprocess.run(
        ["bash", str(SCRIPT), "--no-setup", "--python", sys.executable, *args],
        capture_output=True, text=True, env=env, timeout=timeout,
    )  # fmt: skip


def test_script_parses_and_dry_run_writes_nothing(tmp_path):
    assert subprocess.run(["bash", "-n", str(SCRIPT)]).returncode == 0
    out = tmp_path / "out"
    done = _run("--dry-run", "--no-cuda", "--out-dir", str(out), "--work-dir", str(out))
    assert done.returncode == 0, done.stdout + done.stderr
    assert "CUDA steps skipped" in done.stdout
    for step in ("stats-llvm", "speed-llvm", "compare-llvm"):
        assert f"{step} (timeout" in done.stdout
    assert not out.exists()


def test_without_a_gpu_the_llvm_steps_run_reduced(tmp_path):
    fake = tmp_path / "bin"
    fake.mkdir()
    (fake / "nvidia-smi").write_text("#!/bin/sh\necho 'Fake GPU, 1.0, 1 MiB'\n")
    (fake / "nvidia-smi").chmod(0o755)
    env = {**os.environ, "PATH": f"{fake}:{os.environ['PATH']}", "CUDA_VISIBLE_DEVICES": ""}
    out, work = tmp_path / "results", tmp_path / "work"
    done = _run("--out-dir", str(out), "--work-dir", str(work), "--budget", "300", env=env)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "cuda variant did not initialise" in done.stdout
    assert "CUDA steps skipped, LLVM steps reduced" in done.stdout
    data = json.loads((out / "gpu-check.json").read_text())
    assert data["mode"] == "reduced" and not data["cuda"]["available"] and data["all_ok"]
    steps = {s["name"]: s for s in data["steps"]}
    assert {n for n, s in steps.items() if s["status"] == "skipped"} == {
        "stats-cuda", "speed-cuda", "compare-cuda",
    }  # fmt: skip
    assert steps["stats-llvm"]["result"]["passed"] >= 1
    assert steps["speed-llvm"]["result"]["ours_msamples_per_s"] > 0
    assert set(steps["compare-llvm"]["result"]["methods"]) >= {"independent", "multiview"}
    md = (out / "gpu-check.md").read_text()
    assert "| compare-llvm | llvm | ok |" in md and "CUDA steps skipped" in md
