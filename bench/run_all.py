"""Run every benchmark script in ``bench/`` (``bench_*.py``) in turn, in this process.

Each script's ``main(argv)`` is called with ``--backend BACKEND`` plus any extra
arguments given after ``--`` (they go to every script, so use only options all
scripts share).  The backend is chosen once per process, which is why it is an
option here and not per script.

    .venv/bin/python bench/run_all.py                    # all benchmarks, LLVM
    .venv/bin/python bench/run_all.py --backend cuda
    .venv/bin/python bench/run_all.py --only speed -- --repeats 1
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
import traceback

from common import BENCH_DIR


def scripts() -> list[str]:
    """Module names of the benchmark scripts, sorted."""
    return sorted(p.stem for p in BENCH_DIR.glob("bench_*.py"))


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1 :]
    p = argparse.ArgumentParser(description="Run all bench/bench_*.py scripts in turn.")
    p.add_argument("--backend", default="llvm", choices=("llvm", "cuda"))
    p.add_argument(
        "--only", action="append", default=[], help="run only bench_NAME.py (repeatable)"
    )
    p.add_argument("--list", action="store_true", help="list the scripts and stop")
    args = p.parse_args(argv)

    names = scripts()
    if args.only:
        wanted = {n if n.startswith("bench_") else f"bench_{n}" for n in args.only}
        unknown = wanted - set(names)
        if unknown:
            p.error(f"no such benchmark: {', '.join(sorted(unknown))}; have {', '.join(names)}")
        names = [n for n in names if n in wanted]
    if args.list:
        print("\n".join(names))
        return 0

    if str(BENCH_DIR) not in sys.path:
        sys.path.insert(0, str(BENCH_DIR))
    failed = []
    for name in names:
        print(f"=== {name} ===", flush=True)
        t0 = time.perf_counter()
        try:
            importlib.import_module(name).main(["--backend", args.backend, *extra])
        except Exception:  # keep going: one broken benchmark should not hide the others
            traceback.print_exc()
            failed.append(name)
        print(f"=== {name}: {time.perf_counter() - t0:.1f} s ===\n", flush=True)
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
