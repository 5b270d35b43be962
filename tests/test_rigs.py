"""Rig geometry: stereo, grid, orbit and frames around one base camera."""

import math

import numpy as np
import pytest

from mvpt.errors import MvptError
from mvpt.observers import (
    Observer,
    Rig,
    parse_rig,
    rig_frames,
    rig_grid,
    rig_orbit,
    rig_stereo,
    validate_observers,
)

# A camera looking obliquely (not along an axis), so that bugs in the basis show.
BASE = Observer(name="cam", origin=(1.0, 2.0, 4.0), target=(0.2, 0.1, -0.3), up=(0.0, 1.0, 0.0))


def forward(o: Observer) -> np.ndarray:
    return o.basis()[2]


def origin(o: Observer) -> np.ndarray:
    return np.asarray(o.origin, dtype=float)


def test_stereo_parallel():
    left, right = rig_stereo(BASE, 0.065)
    r, _, f = BASE.basis()
    assert np.allclose(origin(right) - origin(left), 0.065 * r)
    assert np.allclose(0.5 * (origin(left) + origin(right)), origin(BASE))
    assert np.allclose(forward(left), f) and np.allclose(forward(right), f)
    assert left.name != right.name
    validate_observers([left, right])


def test_stereo_convergence_axes_meet_at_distance():
    conv = 2.5
    left, right = rig_stereo(BASE, 0.1, conv)
    assert np.isclose(np.linalg.norm(origin(right) - origin(left)), 0.1)
    # closest approach of the two optical axes
    p, q = origin(left), origin(right)
    u, v = forward(left), forward(right)
    w = p - q
    a, b, c, d, e = u @ u, u @ v, v @ v, u @ w, v @ w
    s = (b * e - c * d) / (a * c - b * b)
    t = (a * e - b * d) / (a * c - b * b)
    pl, pr = p + s * u, q + t * v
    assert np.linalg.norm(pl - pr) < 1e-9
    meet = 0.5 * (pl + pr)
    assert np.allclose(meet, origin(BASE) + conv * forward(BASE))
    assert not np.allclose(forward(left), forward(right))


@pytest.mark.parametrize("cols, rows", [(3, 3), (4, 2), (1, 5), (1, 1)])
def test_grid(cols, rows):
    spacing = 0.05
    cams = rig_grid(BASE, cols, rows, spacing)
    assert len(cams) == cols * rows
    assert len({c.name for c in cams}) == len(cams)
    assert np.allclose(np.mean([origin(c) for c in cams], axis=0), origin(BASE))
    r, u, f = BASE.basis()
    for c in cams:
        assert np.allclose(forward(c), f)  # parallel optical axes
        assert abs((origin(c) - origin(BASE)) @ f) < 1e-12  # in the image plane
    grid = np.array([origin(c) for c in cams]).reshape(rows, cols, 3)
    if cols > 1:
        assert np.allclose(grid[:, 1:] - grid[:, :-1], spacing * r)
    if rows > 1:
        assert np.allclose(grid[1:] - grid[:-1], -spacing * u)  # row 0 is the top row
    validate_observers(cams)


def test_grid_keeps_thin_lens_focus():
    lens = Observer(
        name="cam", origin=(0, 0, 4), target=(0, 0, 0), aperture_radius=0.02, focus_distance=3.0
    )
    for c in rig_grid(lens, 2, 2, 0.1):
        assert c.focus_distance == 3.0 and c.aperture_radius == 0.02


@pytest.mark.parametrize("count, degrees", [(5, 90.0), (4, 180.0), (2, 30.0)])
def test_orbit(count, degrees):
    cams = rig_orbit(BASE, count, degrees)
    assert len(cams) == count and len({c.name for c in cams}) == count
    t = np.asarray(BASE.target)
    axis = np.asarray(BASE.up) / np.linalg.norm(BASE.up)
    dist = np.linalg.norm(origin(BASE) - t)
    height = (origin(BASE) - t) @ axis
    for c in cams:
        assert c.target == BASE.target
        assert np.isclose(np.linalg.norm(origin(c) - t), dist)
        assert np.isclose((origin(c) - t) @ axis, height)  # rotation about the up axis

    def flat(c):
        v = origin(c) - t
        return v - (v @ axis) * axis

    def angle(a, b):
        return math.degrees(
            math.acos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))
        )

    first, last = flat(cams[0]), flat(cams[-1])
    assert np.isclose(angle(first, last), degrees)
    steps = [angle(flat(a), flat(b)) for a, b in zip(cams, cams[1:], strict=False)]
    assert np.allclose(steps, degrees / (count - 1))
    # centred on the base: the base sits half-way along the arc
    assert np.isclose(angle(first, flat(BASE)), degrees / 2)
    assert np.isclose(angle(last, flat(BASE)), degrees / 2)
    if count % 2:
        assert np.allclose(origin(cams[count // 2]), origin(BASE))


def test_orbit_single_is_the_base():
    (cam,) = rig_orbit(BASE, 1, 90.0)
    assert np.allclose(origin(cam), origin(BASE))


@pytest.mark.parametrize("fps, shutter", [(24.0, 0.5), (30.0, 1.0), (10.0, 2.5)])
def test_frames_shutter_intervals(fps, shutter):
    cams = rig_frames(BASE, 6, fps, shutter)
    assert len(cams) == 6 and len({c.name for c in cams}) == 6
    for i, c in enumerate(cams):
        assert np.isclose(c.t0, i / fps) and np.isclose(c.t1, (i + shutter) / fps)
        assert c.origin == BASE.origin and c.target == BASE.target
    for a, b in zip(cams, cams[1:], strict=False):
        if shutter > 1:
            assert a.t1 > b.t0  # exposures overlap
        else:
            assert a.t1 <= b.t0 + 1e-12


def test_frames_follow_a_camera_path():
    def path(t):
        return Observer(name="p", origin=(t, 0.0, 4.0), target=(t, 0.0, 0.0))

    cams = rig_frames(BASE, 3, 10.0, 0.5, camera_path=path)
    for i, c in enumerate(cams):
        assert np.isclose(c.origin[0], (i + 0.25) / 10.0)  # mid-exposure pose


def test_parse_rig_builds_the_same_rigs():
    assert parse_rig("single", BASE) == [BASE]
    assert parse_rig("stereo:0.065", BASE) == rig_stereo(BASE, 0.065)
    assert parse_rig("stereo:0.065:2", BASE) == rig_stereo(BASE, 0.065, 2.0)
    assert parse_rig(" grid:3x2:0.05 ", BASE) == rig_grid(BASE, 3, 2, 0.05)
    assert parse_rig("orbit:5:90", BASE) == rig_orbit(BASE, 5, 90.0)
    assert parse_rig("frames:4", BASE) == rig_frames(BASE, 4)
    assert parse_rig("frames:4:30:1.5", BASE) == rig_frames(BASE, 4, 30.0, 1.5)


@pytest.mark.parametrize(
    "spec, words",
    [
        ("spiral:3", ["unknown rig 'spiral'", "grid:NxM:SPACING"]),
        ("grid:3:0.05", ["'3' is not NxM", "expected grid:NxM:SPACING"]),
        ("grid:3x3", ["wrong number of fields"]),
        ("stereo", ["wrong number of fields", "stereo:IOD[:CONVERGENCE]"]),
        ("stereo:abc", ["'abc' is not a number"]),
        ("stereo:0", ["> 0"]),
        ("stereo:0.1:-1", ["> 0"]),
        ("grid:0x3:0.1", ["at least 1x1"]),
        ("grid:2x2:0", ["> 0"]),
        ("orbit:0:90", ["at least 1"]),
        ("orbit:3:400", ["[0, 360]"]),
        ("frames:0", ["at least 1"]),
        ("frames:3:0", ["fps"]),
        ("frames:3:24:0", ["shutter"]),
    ],
)
def test_parse_rig_errors(spec, words):
    with pytest.raises(MvptError) as info:
        parse_rig(spec, BASE)
    assert info.value.key == "rig"
    assert "\n" not in str(info.value)
    for word in words:
        assert word in str(info.value)


@pytest.mark.parametrize(
    "spec, words",
    [
        ("stereo:-1", "interocular distance must be > 0"),
        ("grid:0x3:0.1", "at least 1x1"),
        ("orbit:3:400", "[0, 360]"),
        ("frames:2:0", "fps must be > 0"),
        ("grid:3:0.1", "is not NxM"),
    ],
)
def test_rig_spec_is_checked_without_a_camera(spec, words):
    with pytest.raises(MvptError) as info:
        Rig.parse(spec)
    assert info.value.key == "rig" and words in str(info.value)


def test_parsed_rig_builds_what_parse_rig_builds():
    base = Observer(name="cam", origin=(0.0, 0.0, 3.0), target=(0.0, 0.0, 0.0))
    rig = Rig.parse("grid:3x2:0.05")
    assert (rig.kind, rig.args) == ("grid", (3, 2, 0.05))
    assert rig.build(base) == parse_rig("grid:3x2:0.05", base)
