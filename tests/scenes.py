"""A built-in scene and a rig's observers at a test resolution."""

from dataclasses import replace

import mitsuba as mi

from mvpt.observers import Observer, parse_rig
from mvpt.scene.builtin import get_builtin


def builtin_views(name: str, rig: str, res: int) -> tuple[mi.Scene, list[Observer]]:
    """(Mitsuba scene, observers of ``rig`` at res x res) of built-in scene ``name``."""
    builtin = get_builtin(name)
    scene = mi.load_dict(builtin.build())
    return scene, [replace(o, width=res, height=res) for o in parse_rig(rig, builtin.camera)]
