"""A built-in scene and a rig's observers at a test resolution."""

import math
from dataclasses import replace

import mitsuba as mi

from mvpt.observers import Observer, parse_rig
from mvpt.scene.builtin import get_builtin


def builtin_views(name: str, rig: str, res: int) -> tuple[mi.Scene, list[Observer]]:
    """(Mitsuba scene, observers of ``rig`` at res x res) of built-in scene ``name``."""
    builtin = get_builtin(name)
    scene = mi.load_dict(builtin.build())
    return scene, [replace(o, width=res, height=res) for o in parse_rig(rig, builtin.camera)]


def fibonacci_views(
    n: int, radius: float, target=(0.0, 0.0, 0.0), res: int = 16, hemisphere: bool = False, **fields
) -> list[Observer]:
    """n observers on a Fibonacci sphere (or upper hemisphere) of ``radius``
    around ``target``, every one looking at it (``fields``: more Observer fields)."""
    golden = math.pi * (3.0 - math.sqrt(5.0))
    views = []
    for i in range(n):
        y = 1.0 - (i + 0.5) / n if hemisphere else 1.0 - 2.0 * (i + 0.5) / n
        r = math.sqrt(max(0.0, 1.0 - y * y))
        d = (r * math.cos(i * golden), y, r * math.sin(i * golden))
        origin = tuple(t + radius * c for t, c in zip(target, d, strict=True))
        up = (0.0, 0.0, 1.0) if abs(y) > 0.999 else (0.0, 1.0, 0.0)
        views.append(
            Observer(
                name=f"v{i:03d}",
                origin=origin,
                target=tuple(target),
                up=up,
                width=res,
                height=res,
                **fields,
            )  # fmt: skip
        )
    return views
