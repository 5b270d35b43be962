"""Rig geometry: stereo, grid, orbit, sphere, hemisphere, quilt and frames around one
base camera; off-axis views frame the focal plane's rectangle."""

import math

import numpy as np
import pytest

from mvpt.errors import MvptError
from mvpt.observers import (
    POLE_DEGREES,
    Observer,
    Rig,
    focal_distance,
    parse_rig,
    rig_frames,
    rig_grid,
    rig_hemisphere,
    rig_orbit,
    rig_quilt,
    rig_sphere,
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
        ("grid:3x3:0.1:toein", ["'toein' is not 'offaxis'", "grid:NxM:SPACING[:offaxis]"]),
        ("sphere", ["wrong number of fields", "sphere:N[:RADIUS]"]),
        ("sphere:0", ["at least 1"]),
        ("sphere:2.5", ["'2.5' is not a whole number"]),
        ("hemisphere:8:0", ["radius must be > 0"]),
        ("hemisphere:8:1:2", ["wrong number of fields", "hemisphere:N[:RADIUS]"]),
        ("quilt:0", ["at least 1 view"]),
        ("quilt:45:180", ["(0, 180)"]),
        ("quilt:45:x", ["'x' is not a number", "quilt:N[:VIEW_CONE_DEGREES]"]),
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


# ---------------------------------------------------------------------------
# Sphere, hemisphere
# ---------------------------------------------------------------------------

TARGET = (0.3, -0.2, 0.5)


@pytest.mark.parametrize("count", [1, 7, 32, 200])
@pytest.mark.parametrize("half", [False, True], ids=["sphere", "hemisphere"])
def test_sphere_points_look_at_the_target(count, half):
    make = rig_hemisphere if half else rig_sphere
    cams = make(BASE, count, target=TARGET)
    validate_observers(cams)  # distinct names, no up along a view direction
    t = np.asarray(TARGET)
    radius = np.linalg.norm(origin(BASE) - t)  # default: the base camera's distance
    axis = np.asarray(BASE.up) / np.linalg.norm(BASE.up)
    offsets = np.array([origin(c) - t for c in cams])
    assert len(cams) == count and len({tuple(o) for o in offsets.round(9)}) == count
    assert np.allclose(np.linalg.norm(offsets, axis=1), radius)
    for c, off in zip(cams, offsets, strict=True):
        assert c.target == TARGET
        assert np.allclose(forward(c), -off / radius)
        assert c.principal_point is None
        # up: the base's, or near the poles the fallback, never close to the view
        sin_up = np.linalg.norm(np.cross(np.asarray(c.up), axis))
        assert sin_up < 1e-9 or abs(off @ axis) / radius > math.cos(math.radians(POLE_DEGREES))
        assert np.linalg.norm(np.cross(np.asarray(c.up), forward(c))) > 0.1
    heights = offsets @ axis / radius
    if half:
        assert (heights > 0).all()
    if count >= 32:
        # Equal areas per point: the mean height is 0 on the sphere, 1/2 on the half.
        assert abs(heights.mean() - (0.5 if half else 0.0)) < 1.0 / count
        assert np.linalg.norm(offsets.mean(axis=0) / radius - (0.5 * axis if half else 0)) < 0.05


def test_sphere_radius_and_thin_lens_focus():
    lens = Observer("cam", (0, 1, 4), (0, 0, 0), aperture_radius=0.05, focus_distance=2.0, fov=30)
    cams = parse_rig("sphere:12:2.5", lens, target=(0, 0.5, 0))
    assert parse_rig("sphere:12:2.5", lens, target=(0, 0.5, 0)) == rig_sphere(
        lens, 12, 2.5, (0, 0.5, 0)
    )
    for c in cams:
        assert np.isclose(np.linalg.norm(origin(c) - np.array([0, 0.5, 0])), 2.5)
        assert c.focus_distance == 2.5 and c.aperture_radius == 0.05 and c.fov == 30
    assert [c.name for c in cams[:2]] == ["cam-sphere000", "cam-sphere001"]
    assert parse_rig("hemisphere:3", lens)[2].name == "cam-hemisphere002"


def test_sphere_about_the_camera_needs_a_radius():
    with pytest.raises(MvptError, match="sphere:N:RADIUS"):
        rig_sphere(BASE, 4, target=BASE.origin)


# ---------------------------------------------------------------------------
# Quilt and off-axis grid: the focal plane's rectangle fills every film
# ---------------------------------------------------------------------------


def _focal_rectangle(base: Observer, depth: float) -> np.ndarray:
    """World corners of the rectangle the base camera frames on the plane at ``depth``,
    in the order of the film corners (0, 0), (W, 0), (0, H), (W, H)."""
    right, up, fwd = base.basis()
    sx, sy = base.axis_shift()
    tx = base.tan_half_fov
    ty = tx * base.height / base.width
    corners = []
    for fy in (0, 1):
        for fx in (0, 1):
            a = sx + (1 - 2 * fx) * tx  # camera frame x is left
            b = sy + (1 - 2 * fy) * ty
            corners.append(np.asarray(base.origin) + depth * (fwd - a * right + b * up))
    return np.array(corners)


def _assert_frame_the_rectangle(base, cams, depth):
    """The focal rectangle's corners project onto every view's film corners,
    through the lens centre and (thin lenses focused there) any lens point."""
    import mitsuba as mi

    from mvpt.camera import CameraArray

    corners = np.tile(_focal_rectangle(base, depth), (len(cams), 1))  # 4 lanes per view
    k = np.repeat(np.arange(len(cams)), 4)
    size = np.array([[c.width, c.height] for c in cams], dtype=float)[k]
    expected = np.tile([[0, 0], [1, 0], [0, 1], [1, 1]], (len(cams), 1)) * size
    array = CameraArray(cams)
    rng = np.random.default_rng(0)
    for u in (np.full((len(k), 2), 0.5), rng.random((len(k), 2))):
        proj = array.project(mi.UInt32(k), mi.Point3f(*corners.T), mi.Point2f(*u.T))
        assert np.abs(np.array(proj.film).T - expected).max() < 2e-3 * size.max()


OFFAXIS_BASES = {
    "pinhole": Observer(
        "cam", (1.0, 2.0, 4.0), (0.2, 0.1, -0.3), (0.0, 1.0, 0.0), fov=40, width=48, height=32
    ),
    "thin-lens": Observer(
        "cam",
        (1.0, 2.0, 4.0),
        (0.2, 0.1, -0.3),
        fov=50,
        width=40,
        height=40,
        aperture_radius=0.1,
        focus_distance=4.5,
    ),
    "shifted": Observer(
        "cam",
        (1.0, 2.0, 4.0),
        (0.2, 0.1, -0.3),
        fov=40,
        width=48,
        height=32,
        principal_point=(20.5, 19.0),
    ),
}


def _focus_target(base: Observer) -> tuple:
    """The point at the base's focus distance on its axis (4.5 units for all three)."""
    return tuple(np.asarray(base.origin) + 4.5 * base.basis()[2])


@pytest.mark.parametrize("kind", list(OFFAXIS_BASES))
@pytest.mark.parametrize("count, cone", [(8, 35.0), (45, 40.0), (2, 10.0)])
def test_quilt_frames_the_focal_plane(kind, count, cone):
    base = OFFAXIS_BASES[kind]
    target = _focus_target(base)
    cams = rig_quilt(base, count, cone, target)
    validate_observers(cams)
    depth = focal_distance(base, target)
    assert np.isclose(depth, 4.5)
    right, up, fwd = base.basis()
    offsets = np.array([(origin(c) - origin(base)) @ right for c in cams])
    for c in cams:  # on the line along the right axis, parallel axes
        assert np.allclose(origin(c) - origin(base), ((origin(c) - origin(base)) @ right) * right)
        assert np.allclose(c.basis()[2], fwd) and np.allclose(c.basis()[1], up)
        assert c.focus_distance == base.focus_distance
    assert (np.diff(offsets) > 0).all()  # left to right
    # Evenly spread angles over the view cone, seen from the focal plane's centre.
    angles = np.degrees(np.arctan(offsets / depth))
    assert np.allclose(angles, np.linspace(-cone / 2, cone / 2, count))
    _assert_frame_the_rectangle(base, cams, depth)
    assert [c.name for c in cams[:2]] == ["cam-quilt000", "cam-quilt001"]


def test_quilt_of_one_is_the_base():
    (cam,) = rig_quilt(OFFAXIS_BASES["shifted"], 1, target=(0.2, 0.1, -0.3))
    assert cam.origin == OFFAXIS_BASES["shifted"].origin
    assert np.allclose(cam.principal_point, OFFAXIS_BASES["shifted"].principal_point)


@pytest.mark.parametrize("kind", list(OFFAXIS_BASES))
def test_offaxis_grid_frames_the_focal_plane(kind):
    base = OFFAXIS_BASES[kind]
    target = _focus_target(base)
    cams = parse_rig("grid:4x3:0.3:offaxis", base, target=target)
    plain = rig_grid(base, 4, 3, 0.3)
    assert [c.origin for c in cams] == [c.origin for c in plain]  # the same places
    assert [c.name for c in cams] == [c.name for c in plain]
    assert all(c.principal_point is not None for c in cams)
    _assert_frame_the_rectangle(base, cams, focal_distance(base, target))


def test_offaxis_needs_the_target_in_front():
    behind = tuple(np.asarray(BASE.origin) - BASE.basis()[2])
    for spec in ("quilt:8", "grid:2x2:0.1:offaxis"):
        with pytest.raises(MvptError) as info:
            parse_rig(spec, BASE, target=behind)
        assert info.value.key == "target" and "in front" in str(info.value)


def test_rigs_that_use_a_target():
    uses = {
        s: Rig.parse(s).uses_target
        for s in ("orbit:3:90", "sphere:4", "hemisphere:4", "quilt:8", "grid:2x2:0.1:offaxis")
    }
    assert all(uses.values())
    assert not any(
        Rig.parse(s).uses_target for s in ("single", "stereo:0.1", "grid:2x2:0.1", "frames:3")
    )


def test_orbit_about_a_given_target():
    cams = rig_orbit(BASE, 6, 360, target=TARGET)
    for c in cams:
        assert c.target == TARGET
        assert np.isclose(np.linalg.norm(origin(c) - TARGET), np.linalg.norm(origin(BASE) - TARGET))
    assert np.allclose(origin(cams[0]), origin(BASE))
