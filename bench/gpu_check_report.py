"""The results file of ``bench/gpu_check.sh``: gpu-check.json and gpu-check.md.

Reads the steps the script ran (WORK/steps.tsv: name, backend, status, seconds,
exit code, time limit, note, command) and what each one left: the pytest
summary line of the statistical tests, the speed benchmark's JSON, the
comparison's summary.json.  Standard library only (it runs where Mitsuba may not).

    .venv/bin/python bench/gpu_check_report.py --work-dir bench/cache/gpu-check
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import time
from importlib import metadata
from pathlib import Path

FIELDS = ("name", "backend", "status", "seconds", "rc", "timeout_s", "note", "command")


def read_steps(work: Path) -> list[dict]:
    steps = []
    for line in (work / "steps.tsv").read_text().splitlines():
        step = dict(zip(FIELDS, line.split("\t"), strict=False))
        step["seconds"] = float(step.get("seconds") or 0)
        step["rc"] = None if step.get("rc") in (None, "-") else int(step["rc"])
        step["timeout_s"] = int(step.get("timeout_s") or 0)
        if step["status"] != "skipped":
            step["log"] = str(work / f"{step['name']}.log")
        step["result"] = result_of(step, work)
        steps.append(step)
    return steps


def result_of(step: dict, work: Path) -> dict | None:
    """What a finished step found (None where it left nothing to read)."""
    if step["status"] == "skipped":
        return None
    kind = step["name"].split("-")[0]
    try:
        if kind == "stats":
            return pytest_counts((work / f"{step['name']}.log").read_text())
        if kind == "speed":
            return speed_result(work / step["name"], step["backend"])
        if kind == "compare":
            return compare_result(work / step["name"] / "summary.json")
    except (OSError, ValueError, KeyError, StopIteration):
        return None
    return None


def pytest_counts(log: str) -> dict | None:
    """{"passed": n, "failed": n, ...} from pytest's last summary line."""
    lines = [ln for ln in log.splitlines() if re.search(r"\d+ (passed|failed|error)", ln)]
    if not lines:
        return None
    return {word: int(n) for n, word in re.findall(r"(\d+) (\w+)", lines[-1])}


def speed_result(folder: Path, backend: str) -> dict:
    data = json.loads(next(folder.glob(f"speed-*-{backend}.json")).read_text())
    e = data["samplers"]["independent"]
    return {
        "variant": data["variant"],
        "config": f"{data['rig']}, {data['resolution']}x{data['resolution']}, {data['spp']} spp",
        "mitsuba_msamples_per_s": e["mitsuba"]["msamples_per_s"],
        "ours_msamples_per_s": e["ours"]["msamples_per_s"],
        "ratio_ours_over_mitsuba": e["ratio_ours_over_mitsuba"],
        "pixel_means_agree_1pct": e["pixel_means_agree_1pct"],
    }


def compare_result(path: Path) -> dict:
    s = json.loads(path.read_text())
    return {
        "variant": s["variant"],
        "config": f"{s['scene']}, {len(s['observers'])} views, {s['time']:g} s per method",
        "methods": {
            name: {
                "spp_mean": m["spp_mean"],
                "seconds": m["seconds"],
                "mse_ratio_over_path": m["speedup"],
            }
            for name, m in s["methods"].items()
        },
    }


def machine(gpu: str) -> dict:
    def version(name: str) -> str | None:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return None

    return {
        "cpus": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "mitsuba": version("mitsuba"),
        "drjit": version("drjit"),
        "gpu": gpu or None,
    }


def summary_text(step: dict) -> str:
    r = step["result"]
    if not r:
        return step.get("note") or ""
    kind = step["name"].split("-")[0]
    if kind == "stats":
        return ", ".join(f"{n} {w}" for w, n in r.items())
    if kind == "speed":
        return (
            f"{r['config']}: ours {r['ours_msamples_per_s']:.1f} Ms/s, Mitsuba"
            f" {r['mitsuba_msamples_per_s']:.1f} Ms/s, ratio {r['ratio_ours_over_mitsuba']:.2f}"
            f", means agree: {'yes' if r['pixel_means_agree_1pct'] else 'NO'}"
        )
    methods = ", ".join(
        f"{n} {m['mse_ratio_over_path']:.2f}x ({m['spp_mean']:.0f} spp)"
        for n, m in r["methods"].items()
        if n != "path"
    )
    return f"{r['config']}; MSE ratio over Mitsuba's path: {methods}"


def render_markdown(data: dict) -> str:
    m = data["machine"]
    lines = [
        f"# GPU check ({data['mode']}), {data['date']}",
        "",
        f"GPU: {m['gpu'] or 'none'}"
        + ("" if data["cuda"]["available"] else f" (CUDA steps skipped: {data['cuda']['reason']})"),
        f"Machine: {m['cpus']} CPUs, {m['platform']}, Python {m['python']},"
        f" Mitsuba {m['mitsuba']}, Dr.Jit {m['drjit']}.",
        f"Total: {data['total_seconds']:.0f} s of a {data['budget_seconds']} s budget.",
        "",
        "| step | backend | status | seconds | what it found |",
        "|---|---|---|---|---|",
    ]
    for s in data["steps"]:
        lines.append(
            f"| {s['name']} | {s['backend']} | {s['status']} | {s['seconds']:.0f} |"
            f" {summary_text(s)} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Write gpu-check.json/.md from the steps' outputs.")
    p.add_argument("--work-dir", type=Path, default=Path("bench/cache/gpu-check"))
    p.add_argument("--out-dir", type=Path, default=Path("bench/results"))
    p.add_argument("--mode", default="full", choices=("full", "reduced"))
    p.add_argument("--gpu", default="")
    p.add_argument("--cuda-reason", default="")
    p.add_argument("--budget", type=int, default=600)
    p.add_argument("--seconds", type=float, default=0.0)
    args = p.parse_args(argv)
    steps = read_steps(args.work_dir)
    data = {
        "benchmark": "gpu_check",
        "date": time.strftime("%Y-%m-%d %H:%M:%S%z"),
        "mode": args.mode,
        "cuda": {"available": not args.cuda_reason, "reason": args.cuda_reason or None},
        "machine": machine(args.gpu),
        "budget_seconds": args.budget,
        "total_seconds": args.seconds,
        "all_ok": all(s["status"] in ("ok", "skipped") for s in steps),
        "steps": steps,
    }
    args.out_dir.mkdir(parents=True, exist_ok=True)
    (args.out_dir / "gpu-check.json").write_text(json.dumps(data, indent=2) + "\n")
    (args.out_dir / "gpu-check.md").write_text(render_markdown(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
