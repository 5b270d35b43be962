"""The output folder, created and tested for writing before any rendering."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import MvptError


def prepare_out(path: str | Path, flag: str = "--out") -> Path:
    """Create ``path`` (and its parents) and write and remove a file there;
    one-line MvptError ``--out PATH: why`` where that fails."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise MvptError(f"{flag} {path}: is a file, not a folder") from None
    except OSError as e:
        raise MvptError(f"{flag} {path}: cannot create the folder: {e.strerror or e}") from None
    if not out.is_dir():
        raise MvptError(f"{flag} {path}: is not a folder")
    probe = out / f".mvpt-write-test-{os.getpid()}"
    try:
        probe.write_bytes(b"mvpt\n")
        probe.unlink()
    except OSError as e:
        raise MvptError(f"{flag} {path}: cannot write there: {e.strerror or e}") from None
    return out
