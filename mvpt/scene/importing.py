"""What the scene-file importers (glTF, USD) share.

An importer returns an :class:`ImportedScene`, which
:func:`mvpt.scene.loader.load_scene` makes a ``LoadedScene``.  Importers also
share the environment map given by ``--envmap`` (:func:`envmap_emitter`), the
list of what could not be mapped (:class:`Fallbacks`) and how node and prim
names become Mitsuba ids and observer names (:class:`Names`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import MvptError
from ..observers import Observer
from .animation import Animation

if TYPE_CHECKING:  # pragma: no cover
    import mitsuba as mi

#: Environment map formats Mitsuba's ``envmap`` reads.
ENVMAP_FORMATS = (".exr", ".hdr", ".rgbe", ".pfm", ".png", ".jpg", ".jpeg")


@dataclass
class ImportedScene:
    """What an importer made of a file (the fields of ``LoadedScene`` it fills)."""

    scene: mi.Scene
    cameras: list[Observer]
    animation: Animation | None = None
    fallbacks: list[str] = field(default_factory=list)
    animations: tuple[str, ...] = ()
    time_range: tuple[float, float] | None = None
    lights: list[str] = field(default_factory=list)
    materials: list[str] = field(default_factory=list)


def envmap_emitter(path: str | None, key: str = "envmap") -> dict | None:
    """The Mitsuba ``envmap`` emitter of an environment map file (lat-long, +Y up,
    Mitsuba's convention, which glTF's +Y up and USD's Y-up stages share); None
    without one.  A missing or unreadable file is one error line."""
    if path is None:
        return None
    p = Path(path).expanduser().resolve()
    if not p.is_file():
        raise MvptError(f"environment map {p} does not exist", key=key)
    if p.suffix.lower() not in ENVMAP_FORMATS:
        raise MvptError(
            f"{p} is not an environment map Mitsuba reads ({', '.join(ENVMAP_FORMATS)})", key=key
        )
    return {"type": "envmap", "filename": str(p)}


class Fallbacks:
    """What could not be mapped and what was done instead: one line per kind of
    fallback, naming where it happened (node paths, materials), said once."""

    def __init__(self) -> None:
        self._where: dict[str, list[str]] = {}

    def add(self, what: str, where: str) -> None:
        places = self._where.setdefault(what, [])
        if where not in places:
            places.append(where)

    def lines(self, limit: int = 6) -> list[str]:
        out = []
        for what, places in self._where.items():
            shown = ", ".join(places[:limit])
            more = f" and {len(places) - limit} more" if len(places) > limit else ""
            out.append(f"{shown}{more}: {what}")
        return out


class Names:
    """Unique, sanitised names (letters, digits, ``_ -``): Mitsuba ids of shapes
    (animation tracks refer to them) and observer names, from node or prim names."""

    def __init__(self) -> None:
        self._used: set[str] = set()

    def take(self, name: str | None, fallback: str) -> str:
        """``name`` sanitised (``fallback`` if that leaves nothing), made unique with
        a ``-2``, ``-3`` ... suffix."""
        base = re.sub(r"[^A-Za-z0-9_-]+", "_", name or "").strip("_") or fallback
        out, n = base, 1
        while out in self._used:
            n += 1
            out = f"{base}-{n}"
        self._used.add(out)
        return out
