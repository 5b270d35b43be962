"""A built-in scene and a rig's observers at a test resolution; the cache
that keeps one loaded scene alive at a time."""

from dataclasses import replace
from functools import lru_cache

import mitsuba as mi

from mvpt.observers import Observer, parse_rig
from mvpt.scene.builtin import get_builtin

#: The scene caches (:func:`scene_cache`), emptied after every test module (conftest).
SCENE_CACHES: list = []


def scene_cache(load):
    """``load`` cached for one scene (the last one asked for).

    Dr.Jit's virtual calls hold code for every BSDF, emitter and shape alive in
    the process: scenes kept alive make every kernel larger, and its hash (the
    on-disk cache's key) depend on the tests that ran before."""
    cached = lru_cache(maxsize=1)(load)
    SCENE_CACHES.append(cached)
    return cached


def builtin_views(name: str, rig: str, res: int) -> tuple[mi.Scene, list[Observer]]:
    """(Mitsuba scene, observers of ``rig`` at res x res) of built-in scene ``name``."""
    builtin = get_builtin(name)
    scene = mi.load_dict(builtin.build())
    return scene, [replace(o, width=res, height=res) for o in parse_rig(rig, builtin.camera)]


def fibonacci_views(
    n: int, radius: float, target=(0.0, 0.0, 0.0), res: int = 16, hemisphere: bool = False, **fields
) -> list[Observer]:
    """n observers of mvpt's sphere (or hemisphere) rig of ``radius`` around
    ``target``, y up, every one looking at it (``fields``: more Observer fields)."""
    from mvpt.observers import rig_hemisphere, rig_sphere

    t = tuple(float(c) for c in target)
    base = Observer(
        name="v", origin=(t[0], t[1], t[2] + radius), target=t, width=res, height=res, **fields
    )
    return (rig_hemisphere if hemisphere else rig_sphere)(base, n, radius, t)
