"""What a render's result depends on, as JSON, and its hash.

One home for hashing a job: the compare references (mvpt.compare.reference)
and the checkpoints (mvpt.checkpoint) build their keys from these parts.
The scene part covers the scene's content: for a file, its path and
SHA-256, and the SHA-256 of every file a Mitsuba XML names (``filename``
attributes: meshes, textures, included files) that exists; the ``-D``
parameters; the import options of glTF files and USD stages where given
(``--animation``, ``--envmap`` and its SHA-256).  The animation part
(:func:`animation_key`) is a hash of what moves.
"""

from __future__ import annotations

import hashlib
import json
import re
import sys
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


def scene_key(
    source: str, params: dict, envmap: str | None = None, animation_name: str | None = None
) -> dict:
    """The scene ("builtin:NAME" or a file's path), its parameters and content, and
    the import options given (``animation_name``; ``envmap`` and its content)."""
    key: dict[str, Any] = {"scene": source, "params": dict(sorted(params.items()))}
    if animation_name is not None:
        key["animation_name"] = animation_name
    if envmap is not None:
        env = Path(envmap).expanduser().resolve()
        key["envmap"] = str(env)
        key["envmap_sha256"] = file_sha256(env) if env.is_file() else None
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


#: Object addresses in reprs (``<function f at 0x7f...>``): they differ run to run.
_ADDRESS = re.compile(r" at 0x[0-9a-fA-F]+")


def animation_key(animation) -> str | None:
    """A hash of an animation (its repr in full), None without one.  Imported
    tracks are functions of the scene file and the import options (both in
    :func:`scene_key`): their reprs count without the functions' addresses."""
    if animation is None:
        return None
    import numpy as np

    with np.printoptions(threshold=sys.maxsize, floatmode="unique"):
        text = _ADDRESS.sub("", repr(animation))
    return key_hash({"animation": text})


def plain(key: dict) -> dict:
    """``key`` as read back from JSON (tuples become lists)."""
    return json.loads(json.dumps(key))


def key_hash(key: dict) -> str:
    """16 hex digits of the SHA-256 of ``key`` as sorted JSON."""
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
