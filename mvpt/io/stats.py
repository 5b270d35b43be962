"""stats.json: render statistics as plain JSON (NumPy values converted)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np


def _plain(value: Any) -> Any:
    """Recursively turn NumPy scalars/arrays, tuples and Paths into JSON-ready values."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple | set):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return _plain(value.item())
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_stats(path: str | Path, stats: dict) -> Path:
    """Write ``stats`` as indented JSON (non-finite floats become null); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_plain(stats), indent=2) + "\n")
    return path


def read_stats(path: str | Path) -> dict:
    """Read a stats.json file back as a dict."""
    return json.loads(Path(path).read_text())
