"""What a render's result depends on, as JSON, and its hash.

One home for hashing a job: the compare references (mvpt.compare.reference)
and the checkpoints (mvpt.checkpoint) build their keys from these parts.
The scene part covers the scene's content: for a file, its path and
SHA-256, and the SHA-256 of every file a Mitsuba XML names (``filename``
attributes: meshes, textures, included files) that exists; the ``-D``
parameters.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import asdict
from pathlib import Path
from typing import Any

from .observers import Observer

_FILENAME = re.compile(rb"""filename\s*=\s*["']([^"'$]+)["']""")


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def scene_key(source: str, params: dict) -> dict:
    """The scene ("builtin:NAME" or a file's path), its parameters and content."""
    key: dict[str, Any] = {"scene": source, "params": dict(sorted(params.items()))}
    if source.startswith("builtin:"):
        return key
    path = Path(source)
    key["scene_sha256"] = file_sha256(path)
    if path.suffix.lower() == ".xml":
        files = {}
        for name in sorted(set(_FILENAME.findall(path.read_bytes()))):
            text = name.decode("utf-8", "replace")
            referenced = path.parent / text
            if referenced.is_file():
                files[text] = file_sha256(referenced)
        if files:
            key["scene_files"] = files
    return key


def observers_key(observers: list[Observer]) -> list[dict]:
    return [asdict(o) for o in observers]


def plain(key: dict) -> dict:
    """``key`` as read back from JSON (tuples become lists)."""
    return json.loads(json.dumps(key))


def key_hash(key: dict) -> str:
    """16 hex digits of the SHA-256 of ``key`` as sorted JSON."""
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
