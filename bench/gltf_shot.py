"""The scripted glTF shot of the glTF motion benchmark (bench_motion.py --scene).

A 2 m room open at the front (white, a red and a green wall: quads) lit by a
quad under its ceiling,
three moving boxes and a dollying camera, all animated over t in [0, 1]:
a box sliding along x (LINEAR), a box turning about y (LINEAR quaternions,
slerped), a box bouncing (CUBICSPLINE), the camera moving in x and z.
Written with tests/gltf_build.py (pygltflib)::

    .venv/bin/python bench/gltf_shot.py bench/cache/shot.glb
    .venv/bin/python bench/gltf_shot.py bench/cache/locked.glb --locked   # a still camera
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from gltf_build import GltfBuilder, box, quad  # noqa: E402

S = math.sqrt(0.5)


def principled(b: GltfBuilder, name: str, rgb, roughness: float, **fields) -> int:
    pbr = {"baseColorFactor": [*rgb, 1.0], "metallicFactor": 0.0, "roughnessFactor": roughness}
    return b.material(name=name, pbrMetallicRoughness=pbr, **fields)


def shot(path: Path, locked: bool = False) -> Path:
    """Write the shot to ``path``; ``locked``: the camera stands still (a locked-off shot)."""
    b = GltfBuilder()
    white = principled(b, "white", (0.8, 0.8, 0.8), 1.0)
    red = principled(b, "red", (0.6, 0.06, 0.05), 1.0)
    green = principled(b, "green", (0.1, 0.4, 0.08), 1.0)
    clay = principled(b, "clay", (0.7, 0.45, 0.3), 0.5)
    blue = principled(b, "blue", (0.15, 0.25, 0.6), 0.3)
    b.use("KHR_materials_emissive_strength")
    lamp = b.material(
        name="lamp",
        emissiveFactor=[1.0, 0.85, 0.6],
        extensions={"KHR_materials_emissive_strength": {"emissiveStrength": 12.0}},
    )
    qp, qn, qu, qi = quad(2, 2)
    lp, ln, lu, li = quad(0.6, 0.5)

    def wall(name, material, translation, rotation):
        mesh = b.mesh(qp, qi, qn, qu, material=material)
        return b.node(name=name, mesh=mesh, translation=translation, rotation=rotation)

    def box_node(name, size, material, **fields):
        p, n, i = box(size)
        return b.node(name=name, mesh=b.mesh(p, i, n, material=material), **fields)

    # Quads face +Z; each wall turned to face the room's centre (x, y, z, w quaternions).
    nodes = [
        wall("floor", white, [0, -1, 0], [-S, 0, 0, S]),
        wall("ceiling", white, [0, 1, 0], [S, 0, 0, S]),
        wall("back", white, [0, 0, -1], [0, 0, 0, 1]),
        wall("red-wall", red, [-1, 0, 0], [0, S, 0, S]),
        wall("green-wall", green, [1, 0, 0], [0, -S, 0, S]),
        b.node(
            name="lamp",
            mesh=b.mesh(lp, li, ln, lu, material=lamp),
            translation=[0, 0.98, 0],
            rotation=[S, 0, 0, S],
        ),  # fmt: skip
        box_node("slider", (0.4, 0.4, 0.4), clay, translation=[-0.5, -0.8, 0.2]),
        box_node("turner", (0.35, 0.8, 0.35), blue, translation=[0.45, -0.6, -0.35]),
        box_node("bouncer", (0.24, 0.24, 0.24), white, translation=[0.0, -0.88, -0.5]),
        b.node(
            name="camera", camera=b.camera(math.radians(40), aspect=1.0), translation=[0, 0, 3.6]
        ),  # fmt: skip
    ]
    half_turn = [0, 1, 0, 0]  # 180 degrees about y: x, y, z, w
    bounce_times = [0.0, 0.5, 1.0]
    bounce = np.array(  # in-tangent, value, out-tangent per key
        [[0, 0, 0], [0.0, -0.88, -0.5], [0, 4, 0],
         [0, 0, 0], [0.0, 0.0, -0.5], [0, 0, 0],
         [0, -4, 0], [0.0, -0.88, -0.5], [0, 0, 0]]
    )  # fmt: skip
    channels = [
        (nodes[6], "translation", [0, 1], [[-0.5, -0.8, 0.2], [0.2, -0.8, 0.5]], "LINEAR"),
        (nodes[7], "rotation", [0, 1], [[0, 0, 0, 1], half_turn], "LINEAR"),
        (nodes[8], "translation", bounce_times, bounce, "CUBICSPLINE"),
    ]
    if not locked:  # a dolly: the camera moves right, up and in
        dolly = [[-0.15, 0, 3.6], [0.15, 0.05, 3.3]]
        channels.append((nodes[9], "translation", [0, 1], dolly, "LINEAR"))
    b.animation(channels, "shot")
    b.scene(nodes)
    return b.save(path)


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "--locked"]
    out = Path(args[0] if args else "bench/cache/shot.glb")
    out.parent.mkdir(parents=True, exist_ok=True)
    print(shot(out, locked="--locked" in sys.argv))
