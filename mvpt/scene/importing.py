"""What the scene-file importers (glTF, USD) share.

An importer returns an :class:`ImportedScene`, which
:func:`mvpt.scene.loader.load_scene` makes a ``LoadedScene``.  Importers also
share the environment map given by ``--envmap`` (:func:`envmap_emitter`), the
list of what could not be mapped (:class:`Fallbacks`), how node names and prim
paths become Mitsuba ids and observer names (:class:`Names`), textures from
decoded texels (:func:`bitmap`, :func:`srgb_to_linear`) and the camera that
frames a file without one (:func:`framing_camera`).  Their meshes are built by
:mod:`mvpt.scene.meshes`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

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
    Mitsuba's convention, which glTF's +Y up and USD's Y-up stages share; a Z-up
    stage turns it, mvpt.scene.usd.lights); None without one.  A missing file or
    one Mitsuba does not read is one error line."""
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
    fallback, naming where it happened (node or prim paths, materials), said once."""

    def __init__(self) -> None:
        self._where: dict[str, list[str]] = {}

    def add(self, what: str, where: object = "") -> None:
        """Fallback ``what`` at ``where`` (a path, a name; ``""``: the file as a whole)."""
        places = self._where.setdefault(what, [])
        if str(where) not in places:
            places.append(str(where))

    def lines(self, limit: int = 6) -> list[str]:
        """``WHERE, WHERE: what`` per fallback (``and N more`` past ``limit`` places;
        ``what`` alone where it was said of the file as a whole only)."""
        out = []
        for what, places in self._where.items():
            places = [p for p in places if p]
            shown = ", ".join(places[:limit])
            more = f" and {len(places) - limit} more" if len(places) > limit else ""
            out.append(f"{shown}{more}: {what}" if places else what)
        return out


#: What an id may not hold (ids are letters, digits, ``_`` and ``-``).
_NOT_ID = re.compile(r"[^A-Za-z0-9_-]+")


class Names:
    """Unique, sanitised names (letters, digits, ``_ -``): Mitsuba ids of shapes
    (animation tracks refer to them) and observer names, from glTF node names
    (:meth:`take`) or USD prim paths (:meth:`path`)."""

    def __init__(self) -> None:
        self._used: set[str] = set()

    def take(self, name: str | None, fallback: str) -> str:
        """``name`` sanitised (``fallback`` if that leaves nothing), made unique with
        a ``-2``, ``-3`` ... suffix."""
        return self._unique(_NOT_ID.sub("_", name or "").strip("_") or fallback)

    def path(self, path: object) -> str:
        """A prim path as an id: ``/World/Box`` -> ``World-Box`` (``root`` for
        ``/``), made unique as :meth:`take` does (prim names hold no ``-``, so
        distinct prim paths give distinct ids without a suffix)."""
        return self._unique(_NOT_ID.sub("_", str(path).strip("/").replace("/", "-")) or "root")

    def _unique(self, base: str) -> str:
        out, n = base, 1
        while out in self._used:
            n += 1
            out = f"{base}-{n}"
        self._used.add(out)
        return out


def srgb_to_linear(v: np.ndarray) -> np.ndarray:
    """The sRGB transfer curve inverted (IEC 61966-2-1), in the input's precision."""
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def bitmap(
    texels: np.ndarray, wrap_mode: str, nearest: bool = False, to_uv: np.ndarray | None = None
) -> mi.Texture:
    """A Mitsuba ``bitmap`` texture of linear ``texels`` (H, W, C; the first row at
    v = 0) as they are (``raw``), with its wrap mode, a nearest or bilinear filter
    and ``to_uv`` (a 3x3 matrix on the texture coordinates; None: none)."""
    import mitsuba as mi

    spec = {
        "type": "bitmap",
        "data": mi.TensorXf(np.ascontiguousarray(texels, dtype=np.float32)),
        "raw": True,
        "filter_type": "nearest" if nearest else "bilinear",
        "wrap_mode": wrap_mode,
    }
    if to_uv is not None:
        spec["to_uv"] = mi.ScalarTransform3f(np.asarray(to_uv, dtype=np.float64).tolist())
    return mi.load_dict(spec)


def framing_camera(
    lo, hi, fov: float | None = None, z_up: bool = False, t: float | None = None
) -> Observer:
    """A camera called ``camera`` that frames the box [lo, hi] (its bounding sphere
    fills ``fov``, default the Observer's) from the front: on +Z looking down -Z,
    +Y up; on a Z-up scene from -Y, +Z up.  ``t``: its shutter, the instant t
    (None: the Observer's default).  A box that is not finite is [-1, 1]^3."""
    lo = None if lo is None else np.asarray(lo, dtype=np.float64)
    hi = None if hi is None else np.asarray(hi, dtype=np.float64)
    if lo is None or hi is None or not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        lo, hi = -np.ones(3), np.ones(3)
    centre, radius = 0.5 * (lo + hi), max(0.5 * float(np.linalg.norm(hi - lo)), 1e-3)
    base = Observer("camera", (0.0, 0.0, 1.0), (0.0, 0.0, 0.0))
    fov = base.fov if fov is None else fov
    distance = radius / math.sin(math.radians(fov / 2))
    back = np.array([0.0, -1.0, 0.0]) if z_up else np.array([0.0, 0.0, 1.0])
    shutter = {} if t is None else {"t0": t, "t1": t}
    return Observer(
        "camera",
        _vec(centre + distance * back),
        _vec(centre),
        (0.0, 0.0, 1.0) if z_up else (0.0, 1.0, 0.0),
        fov,
        **shutter,
    )


def _vec(a) -> tuple[float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]))
