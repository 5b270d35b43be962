"""Helpers shared by the benchmark scripts in ``bench/``.

Conventions every ``bench/*.py`` script follows (``bench/run_all.py`` relies on them):

* it defines ``main(argv: list[str] | None = None)`` and parses ``argv`` with argparse;
* it accepts ``--backend llvm|cuda`` and selects it with :func:`select_backend`
  before anything touches Mitsuba (Dr.Jit's libLLVM must be found first);
* it writes its results under ``bench/results/`` (JSON for machines, Markdown for people).
"""

from __future__ import annotations

import json
import os
import platform
import resource
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

BENCH_DIR = Path(__file__).resolve().parent
RESULTS_DIR = BENCH_DIR / "results"
CACHE_DIR = BENCH_DIR / "cache"


def select_backend(name: str) -> str:
    """Select the Dr.Jit backend (before Mitsuba is used); returns the Mitsuba variant."""
    from mvpt.backend import set_backend

    return set_backend(name)


def timed(fn: Callable[[], object]) -> tuple[float, object]:
    """(wall seconds, result) of ``fn()``; ``fn`` must finish its GPU/CPU work itself."""
    t0 = time.perf_counter()
    result = fn()
    return time.perf_counter() - t0, result


def median(values: list[float]) -> float:
    return float(statistics.median(values))


def peak_rss_mib() -> float:
    """Peak resident set size of this process so far, in MiB."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    # Linux reports KiB, macOS bytes.
    return rss / (1024 * 1024) if sys.platform == "darwin" else rss / 1024


def machine_info(variant: str | None = None) -> dict:
    """Where the numbers come from: CPU count, platform, library versions, variant."""
    import drjit as dr
    import mitsuba as mi

    info = {
        "cpu_count": os.cpu_count(),
        "affinity_cpus": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "mitsuba": mi.__version__,
        "drjit": dr.__version__,
        "variant": variant or mi.variant(),
        "drjit_threads": dr.thread_count() if hasattr(dr, "thread_count") else None,
        "libllvm": os.environ.get("DRJIT_LIBLLVM_PATH"),
    }
    if info["variant"] and info["variant"].startswith("cuda"):
        try:
            import subprocess

            out = subprocess.run(
                ["nvidia-smi", "--query-gpu=name,driver_version", "--format=csv,noheader"],
                capture_output=True,
                text=True,
                timeout=10,
            )
            info["gpu"] = out.stdout.strip() or None
        except (OSError, subprocess.SubprocessError):
            info["gpu"] = None
    return info


def read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def write_json(path: Path, data: dict) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n")
    return path


def write_text(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def markdown_table(headers: list[str], rows: list[list[str]]) -> str:
    """A GitHub-flavoured Markdown table (cells already formatted as strings)."""
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- reference cache
#
# A reference is two independent halves (h1, h2) of a long independent render,
# so that its own noise can be removed from every MSE.  It is cached as .npz
# under bench/cache/, named by a prefix and a hash of its key (a dict of every
# setting it depends on).


def reference_path(key: dict, prefix: str) -> Path:
    import hashlib

    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
    return CACHE_DIR / f"reference-{prefix}-{digest}.npz"


def load_reference(key: dict, prefix: str) -> dict | None:
    """The cached reference for ``key``, or None (missing, unreadable or another key)."""
    import numpy as np

    path = reference_path(key, prefix)
    if not path.exists():
        return None
    try:
        with np.load(path) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("key") != key:
                return None
            return {"h1": z["h1"], "h2": z["h2"], **meta, "cached": True, "path": str(path)}
    except (OSError, ValueError, KeyError):
        return None


def render_reference(
    key: dict, prefix: str, render_half, seeds, log, no_cache: bool = False, note: str = ""
) -> dict:
    """Render the two halves with ``render_half(seed)`` (a dict with "images",
    "seconds", "spp", each half ``key["spp"] // 2`` spp) and cache them."""
    import numpy as np

    log(f"  reference: rendering 2 x {key['spp'] // 2} spp{note} ...")
    halves, seconds, spp = [], 0.0, 0.0
    for seed in seeds:
        r = render_half(seed)
        halves.append(r["images"])
        seconds += r["seconds"]
        spp += r["spp"]
    log(f"  reference: {spp:.0f} spp took {seconds:.1f} s")
    meta = {"key": key, "spp_actual": spp, "seconds": seconds}
    ref = {"h1": halves[0], "h2": halves[1], **meta, "cached": False}
    if not no_cache:
        path = reference_path(key, prefix)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, h1=halves[0], h2=halves[1], meta=json.dumps(meta))
        ref["path"] = str(path)
    return ref
