"""Summarise a kernel census (tests/kernel_census.py) as a markdown table.

    MVPT_KERNEL_CENSUS=census.json make test        # or pytest with the variable set
    .venv/bin/python bench/census_report.py census.json [--out bench/results/NAME.md]

Says where a cold test suite spends its compile time: per test file, the
largest kernels, and the *shapes* (IR alike but for its numbers) that were
compiled in more than one variant, the literals that cost a compile each.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import typer


def summarise(records: list[dict], top: int = 15) -> str:
    agg = aggregates(records)
    compiled = [r for r in records if not r["disk"]]
    total = agg["compile_seconds"]
    lines = [
        f"{len(records)} kernels not in memory: {len(compiled)} compiled "
        f"({total:.1f} s), {len(records) - len(compiled)} read from the disk cache "
        f"({sum(r['ms'] for r in records if r['disk']) / 1000.0:.1f} s).",
        f"Distinct kernels compiled: {len({r['hash'] for r in compiled})}; "
        f"distinct shapes: {agg['distinct_shapes']}.",
        "",
        "| test file | kernels compiled | compile s | share |",
        "|---|---:|---:|---:|",
    ]
    for name, f in agg["per_file"].items():
        seconds = f["compile_seconds"]
        share = seconds / max(total, 1e-9)
        lines.append(f"| {name} | {f['kernels']} | {seconds:.1f} | {share:.0%} |")

    shapes: dict[str, list[dict]] = defaultdict(list)
    for r in compiled:
        shapes[r["shape"]].append(r)
    lines += [
        "",
        "Shapes compiled in more than one variant (alike but for literals):",
        "",
        "| shape | variants | ops | compile s | tests (first) |",
        "|---|---:|---:|---:|---|",
    ]
    multi = [(k, rs) for k, rs in shapes.items() if len({r["hash"] for r in rs}) > 1]
    multi.sort(key=lambda kv: -sum(r["ms"] for r in kv[1]))
    for key, rs in multi[:top]:
        seconds = sum(r["ms"] for r in rs) / 1000.0
        tests = sorted({r["test"] for r in rs})
        lines.append(
            f"| {key} | {len({r['hash'] for r in rs})} | {max(r['ops'] for r in rs)} | "
            f"{seconds:.1f} | {len(tests)}: {tests[0]} |"
        )
    repeat = sum(sum(r["ms"] for r in rs) - max(r["ms"] for r in rs) for _, rs in multi) / 1000.0
    lines += ["", f"Compile seconds in repeated shapes beyond their first variant: {repeat:.1f}."]
    return "\n".join(lines) + "\n"


def aggregates(records: list[dict]) -> dict:
    """Per test file: kernels compiled and their compile seconds; the totals."""
    compiled = [r for r in records if not r["disk"]]
    per_file: dict[str, dict] = defaultdict(lambda: {"kernels": 0, "compile_seconds": 0.0})
    for r in compiled:
        entry = per_file[r["test"].split("::")[0]]
        entry["kernels"] += 1
        entry["compile_seconds"] += r["ms"] / 1000.0
    return {
        "kernels_compiled": len(compiled),
        "compile_seconds": sum(r["ms"] for r in compiled) / 1000.0,
        "distinct_shapes": len({r["shape"] for r in compiled}),
        "max_ops": max((r["ops"] for r in compiled), default=0),
        "per_file": dict(sorted(per_file.items(), key=lambda kv: -kv[1]["compile_seconds"])),
    }


def main(census: Path, out: Path | None = None, top: int = 15) -> None:
    """Print the summary; with ``--out NAME.md``, write it there and the
    aggregates beside it as NAME.json."""
    records = json.loads(census.read_text())
    text = summarise(records, top)
    if out:
        out.write_text(text)
        out.with_suffix(".json").write_text(json.dumps(aggregates(records), indent=1) + "\n")
    print(text)


if __name__ == "__main__":
    typer.run(main)
