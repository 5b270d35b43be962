"""Helpers shared by the benchmark scripts in ``bench/``.

Conventions every ``bench/*.py`` script follows (``bench/run_all.py`` relies on them):

* it defines ``main(argv: list[str] | None = None)`` and parses ``argv`` with argparse;
* it accepts ``--backend llvm|cuda`` and selects it with :func:`select_backend`
  before anything touches Mitsuba (Dr.Jit's libLLVM must be found first);
* it writes its results under ``bench/results/`` (JSON for machines, Markdown for people);
* methods compared at equal time go through :mod:`mvpt.compare.equal_time` (an
  untimed warm-up pass, then the timed renders in turn, a pass of each at a time).
"""

from __future__ import annotations

import json
import math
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


def load_builtin(name: str, rig: str, resolution: int):
    """(built-in scene, Mitsuba scene, observers at resolution x resolution) of a rig."""
    from dataclasses import replace

    import mitsuba as mi

    from mvpt.observers import parse_rig
    from mvpt.scene.builtin import get_builtin

    builtin = get_builtin(name)
    base = replace(builtin.camera, width=resolution, height=resolution)
    return builtin, mi.load_dict(builtin.build()), parse_rig(rig, base)


def run_entry(run, observers, spp: str = "max") -> dict:
    """A driver's Run as the benchmarks keep it: images (K, H, W, 3), stats, seconds and
    the ``spp`` over the views (their "max" or "mean")."""
    import numpy as np

    values = list(run.spp.values())
    agg = {"max": max, "mean": lambda v: float(np.mean(v))}[spp]
    return {
        "images": np.stack([run.images[o.name] for o in observers]),
        "stats": run.stats,
        "seconds": run.seconds,
        "spp": float(agg(values)) if values else 0.0,
    }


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


def fmt(v, digits: int = 2) -> str:
    """A ratio for a table: n/a for None, inf, else fixed digits."""
    if v is None:
        return "n/a"
    if v == math.inf:
        return "inf"
    return f"{v:.{digits}f}"


def sci(v: float) -> str:
    return f"{v:.3e}"


def pct(v: float, digits: int = 1) -> str:
    return f"{100 * v:.{digits}f} %"


def ratio(a: float, b: float) -> float | None:
    """a / b, or None when it means nothing (b <= 0, or both zero)."""
    if b > 0 and a >= 0:
        return a / b
    if a > 0 and b == 0:
        return math.inf
    return None


def machine_line(m: dict, tail: str = ".") -> str:
    """The Markdown line that says which machine the figures come from."""
    return (
        f"\nMachine: {m['cpu_count']} CPUs ({m['drjit_threads']} Dr.Jit threads), "
        f"{m['platform']}, Python {m['python']}, Mitsuba {m['mitsuba']}, Dr.Jit {m['drjit']}"
        + (f", GPU {m['gpu']}" if m.get("gpu") else "")
        + tail
        + "\n"
    )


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


# ------------------------------------------------------------------------- metrics
#
# Errors of K views (K, H, W, 3) against a two-half reference {"h1", "h2"}: with
# ref = (h1 + h2) / 2, mean((x - ref)^2) - mean((h1 - h2)^2) / 4 estimates the
# true MSE without the reference's own noise ("corrected"; "*_raw" keeps the rest).

REL_EPS = 1e-2
LUMA = (0.2126, 0.7152, 0.0722)
FIREFLY_FACTOR, FIREFLY_OFFSET = 10.0, 0.1
METRICS = ("mse", "relmse", "tonemap_mse", "block_mse")
#: Side of the blocks of ``block_mse``: the error at scales above a pixel (where
#: errors correlated between pixels do not average out).
ERROR_BLOCK = 8


def tonemap(v):
    import numpy as np

    return np.clip(v, 0.0, 1.0) ** (1.0 / 2.2)


def block_means(v, b: int):
    """Means of the whole b x b pixel blocks of an (H, W) or (H, W, C) image."""
    h, w = (v.shape[0] // b) * b, (v.shape[1] // b) * b
    return v[:h, :w].reshape(h // b, b, w // b, b, *v.shape[2:]).mean(axis=(1, 3))


def view_metrics(x, h1, h2) -> dict:
    """Metrics of one view x (H, W, 3) against the two-half reference (h1, h2)."""
    import numpy as np

    x, h1, h2 = (a.astype(np.float64) for a in (x, h1, h2))
    luma = np.array(LUMA)
    ref = 0.5 * (h1 + h2)
    err2 = (x - ref) ** 2
    ref_var = (h1 - h2) ** 2 / 4.0  # per-pixel variance estimate of ref
    denom = ref**2 + REL_EPS
    tm_err2 = (tonemap(x) - tonemap(ref)) ** 2
    tm_var = (tonemap(h1) - tonemap(h2)) ** 2 / 4.0
    y_ref = ref @ luma
    fireflies = np.abs(x @ luma - y_ref) > FIREFLY_FACTOR * y_ref + FIREFLY_OFFSET
    bx, b1, b2 = (block_means(a, ERROR_BLOCK) for a in (x, h1, h2))
    out = {
        "block_mse_raw": ((bx - 0.5 * (b1 + b2)) ** 2).mean(),
        "block_mse_ref_var": ((b1 - b2) ** 2 / 4.0).mean(),
        "mse_raw": err2.mean(),
        "mse_ref_var": ref_var.mean(),
        "relmse_raw": (err2 / denom).mean(),
        "relmse_ref_var": (ref_var / denom).mean(),
        "tonemap_mse_raw": tm_err2.mean(),
        "tonemap_mse_ref_var": tm_var.mean(),
        "fireflies": float(fireflies.sum()),
        "mean_rel_diff": x.mean() / ref.mean() - 1.0 if ref.mean() else float("nan"),
    }
    for m in METRICS:
        out[m] = out[f"{m}_raw"] - out[f"{m}_ref_var"]
    return {k: float(v) for k, v in out.items()}


def image_metrics(images, ref: dict) -> dict:
    """Per-view metrics (K views) averaged over the views; ``per_view`` keeps them."""
    import numpy as np

    per_view = [view_metrics(x, a, b) for x, a, b in zip(images, ref["h1"], ref["h2"], strict=True)]
    mean = {k: float(np.mean([v[k] for v in per_view])) for k in per_view[0]}
    return {**mean, "per_view": per_view}
