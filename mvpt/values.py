"""Checks of values read from job files, each naming the key and the file.

A leaf module (it imports only :mod:`mvpt.errors`), so that every reader of
job tables (:mod:`mvpt.job`, :mod:`mvpt.settings`, :mod:`mvpt.scene.animation`)
can use it without importing one another.
"""

from __future__ import annotations

import difflib
import math
from typing import Any

from .errors import MvptError


def type_name(value: Any) -> str:
    return {
        bool: "a boolean",
        int: "an integer",
        float: "a number",
        str: "a string",
        list: "an array",
        dict: "a table",
    }.get(type(value), type(value).__name__)


def bad_type(value: Any, expected: str, key: str, source: str | None) -> MvptError:
    return MvptError(
        f"must be {expected}, got {value!r} ({type_name(value)})", key=key, source=source
    )


def as_int(value: Any, key: str, source: str | None = None) -> int:
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    raise bad_type(value, "a whole number", key, source)


def as_float(value: Any, key: str, source: str | None = None) -> float:
    if isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value):
        return float(value)
    raise bad_type(value, "a finite number", key, source)


def as_str(value: Any, key: str, source: str | None = None) -> str:
    if isinstance(value, str):
        return value
    raise bad_type(value, "a string", key, source)


def as_bool(value: Any, key: str, source: str | None = None) -> bool:
    if isinstance(value, bool):
        return value
    raise bad_type(value, "true or false", key, source)


def as_vec3(value: Any, key: str, source: str | None = None) -> tuple[float, float, float]:
    if isinstance(value, list) and len(value) == 3:
        return tuple(as_float(v, f"{key}[{i}]", source) for i, v in enumerate(value))  # type: ignore[return-value]
    raise bad_type(value, "three numbers [x, y, z]", key, source)


def as_table(value: Any, key: str, source: str | None = None) -> dict:
    if isinstance(value, dict):
        return value
    raise bad_type(value, "a table", key, source)


def check_keys(table: dict, known: tuple[str, ...], prefix: str, source: str | None) -> None:
    """Refuse the first key of ``table`` not in ``known``, with a did-you-mean."""
    for name in table:
        if name not in known:
            key = f"{prefix}{name}"
            close = difflib.get_close_matches(name, known, n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            where = f"[{prefix.rstrip('.')}]" if prefix else "the top level"
            raise MvptError(
                f"unknown key; {hint}known keys in {where}: {', '.join(known)}",
                key=key,
                source=source,
            )


def rekey(err: MvptError, key_prefix: str, source: str | None) -> MvptError:
    """The same error with ``key_prefix`` in front of its key and ``source`` set."""
    message = str(err)
    if err.source and message.startswith(f"{err.source}: "):
        message = message[len(err.source) + 2 :]
    if err.key and message.startswith(f"{err.key}: "):
        message = message[len(err.key) + 2 :]
    key = f"{key_prefix}{err.key}" if err.key else key_prefix.rstrip(".") or None
    return MvptError(message, key=key, source=source)
