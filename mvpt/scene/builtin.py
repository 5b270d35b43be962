"""Built-in scenes, built in code (no downloads).

Each builder returns a Mitsuba scene dictionary *without* a sensor or an
integrator, and the scene's default camera as an :class:`Observer`; rigs are
built around that camera.  The geometry is Mitsuba's own ``cornell_box()``
(a 2 x 2 x 2 box centred at the origin, camera at z = 3.9).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from ..errors import MvptError
from ..observers import Observer
from .animation import Animation, Keyframe, Track


@dataclass(frozen=True)
class BuiltinScene:
    name: str
    description: str
    build: Callable[[], dict]
    camera: Observer
    #: Builds the scene's animation (None: a static scene).
    animation: Callable[[], Animation] | None = None


CORNELL_CAMERA = Observer(
    name="cam", origin=(0.0, 0.0, 3.9), target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0), fov=39.3077
)


def _rgb(r, g, b):
    return {"type": "rgb", "value": [r, g, b]}


def _cornell_base(floor_bsdf: dict | None = None, back_bsdf: dict | None = None) -> dict:
    """Walls, ceiling and light of the Cornell box; no inner objects."""
    import mitsuba as mi

    T = mi.ScalarTransform4f
    white = {"type": "diffuse", "reflectance": _rgb(0.885809, 0.698859, 0.666422)}
    scene = {
        "type": "scene",
        "white": white,
        "red": {"type": "diffuse", "reflectance": _rgb(0.570068, 0.0430135, 0.0443706)},
        "green": {"type": "diffuse", "reflectance": _rgb(0.105421, 0.37798, 0.076425)},
        "light": {
            "type": "rectangle",
            "to_world": T()
            .translate([0, 0.99, 0.01])
            .rotate([1, 0, 0], 90)
            .scale([0.23, 0.19, 0.19]),
            "bsdf": {"type": "ref", "id": "white"},
            "emitter": {"type": "area", "radiance": _rgb(18.387, 13.9873, 6.75357)},
        },
        "floor": {
            "type": "rectangle",
            "to_world": T().translate([0, -1, 0]).rotate([1, 0, 0], -90),
            "bsdf": floor_bsdf or {"type": "ref", "id": "white"},
        },
        "ceiling": {
            "type": "rectangle",
            "to_world": T().translate([0, 1, 0]).rotate([1, 0, 0], 90),
            "bsdf": {"type": "ref", "id": "white"},
        },
        "back": {
            "type": "rectangle",
            "to_world": T().translate([0, 0, -1]),
            "bsdf": back_bsdf or {"type": "ref", "id": "white"},
        },
        "green-wall": {
            "type": "rectangle",
            "to_world": T().translate([1, 0, 0]).rotate([0, 1, 0], -90),
            "bsdf": {"type": "ref", "id": "green"},
        },
        "red-wall": {
            "type": "rectangle",
            "to_world": T().translate([-1, 0, 0]).rotate([0, 1, 0], 90),
            "bsdf": {"type": "ref", "id": "red"},
        },
    }
    return scene


def _boxes(large_bsdf: dict | None = None, small_bsdf: dict | None = None) -> dict:
    import mitsuba as mi

    T = mi.ScalarTransform4f
    return {
        "large-box": {
            "type": "cube",
            "to_world": T()
            .translate([-0.33, -0.4, -0.28])
            .rotate([0, 1, 0], 18.25)
            .scale([0.3, 0.61, 0.3]),
            "bsdf": large_bsdf or {"type": "ref", "id": "white"},
        },
        "small-box": {
            "type": "cube",
            "to_world": T().translate([0.335, -0.7, 0.38]).rotate([0, 1, 0], -16.996).scale(0.3),
            "bsdf": small_bsdf or {"type": "ref", "id": "white"},
        },
    }


def cornell_box() -> dict:
    """The classic diffuse Cornell box with one area light (Mitsuba's proportions)."""
    return _cornell_base() | _boxes()


def _ggx_conductor(alpha: float, material: str = "Au") -> dict:
    return {"type": "roughconductor", "distribution": "ggx", "alpha": alpha, "material": material}


def _ggx_plastic(alpha: float, rgb) -> dict:
    return {
        "type": "roughplastic",
        "distribution": "ggx",
        "alpha": alpha,
        "diffuse_reflectance": _rgb(*rgb),
    }


def cornell_glossy() -> dict:
    """The Cornell box with a GGX rough-conductor floor and glossy objects.

    Floor: aluminium, alpha 0.1.  Large box: rough plastic, alpha 0.5.  Small box:
    gold, alpha 0.1.  Sphere: copper, alpha 0.01 (nearly a mirror, still glossy).
    """
    import mitsuba as mi

    T = mi.ScalarTransform4f
    scene = _cornell_base(floor_bsdf=_ggx_conductor(0.1, "Al"))
    scene |= _boxes(
        large_bsdf=_ggx_plastic(0.5, (0.2, 0.25, 0.7)),
        small_bsdf=_ggx_conductor(0.1, "Au"),
    )
    scene["sphere"] = {
        "type": "sphere",
        "to_world": T().translate([0.45, -0.15, 0.38]).scale(0.25),
        "bsdf": _ggx_conductor(0.01, "Cu"),
    }
    return scene


def cornell_moving_cubes() -> dict:
    """The box with two glossy GGX cubes; :func:`cornell_moving_cubes_animation` moves them.

    Roughness from 0.5 down to 0.001: gold cube alpha 0.5, back wall alpha 0.05,
    red plastic cube alpha 0.001.  The loaded pose is the pose at t = 0.
    """
    import mitsuba as mi

    T = mi.ScalarTransform4f
    scene = _cornell_base(back_bsdf=_ggx_plastic(0.05, (0.6, 0.6, 0.6)))
    scene["cube-translating"] = {
        "type": "cube",
        "to_world": T().translate([-0.6, -0.75, 0.5]).scale(0.25),
        "bsdf": _ggx_conductor(0.5, "Au"),
    }
    scene["cube-rotating"] = {
        "type": "cube",
        "to_world": T().translate([0.4, -0.7, -0.2]).rotate([0, 1, 0], 30).scale(0.3),
        "bsdf": _ggx_plastic(0.001, (0.7, 0.2, 0.2)),
    }
    return scene


def cornell_moving_cubes_animation() -> Animation:
    """One second (24 frames at 24 fps): the gold cube crosses the box from x = -0.6
    to x = 0.6 in front of the red cube, which turns 180 degrees about y (slerp)."""
    return Animation(
        tracks=(
            Track(
                "cube-translating",
                (Keyframe(0.0), Keyframe(1.0, translate=(1.2, 0.0, 0.0))),
            ),
            Track(
                "cube-rotating",
                (Keyframe(0.0), Keyframe(1.0, rotate=(0.0, 1.0, 0.0, 180.0))),
                interpolation="slerp",
            ),
        )
    )


BUILTIN_SCENES: dict[str, BuiltinScene] = {
    s.name: s
    for s in (
        BuiltinScene(
            "cornell-box",
            "classic diffuse Cornell box, one area light",
            cornell_box,
            CORNELL_CAMERA,
        ),
        BuiltinScene(
            "cornell-glossy",
            "Cornell box, GGX conductor floor, objects of roughness 0.5 / 0.1 / 0.01",
            cornell_glossy,
            CORNELL_CAMERA,
        ),
        BuiltinScene(
            "cornell-moving-cubes",
            "Cornell box with two glossy GGX cubes (roughness 0.5 and 0.001), "
            "animated over t in [0, 1] (render with rig frames:24:24)",
            cornell_moving_cubes,
            CORNELL_CAMERA,
            cornell_moving_cubes_animation,
        ),
    )
}


def get_builtin(name: str) -> BuiltinScene:
    try:
        return BUILTIN_SCENES[name]
    except KeyError:
        raise MvptError(
            f"unknown scene {name!r}; built-in scenes are {', '.join(BUILTIN_SCENES)} "
            "(or give a scene file: Mitsuba .xml, glTF .gltf or .glb)",
            key="scene",
        ) from None
