"""Animation layer: interpolation, binding to Mitsuba scenes, job TOML, MP4 output."""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from mvpt.errors import MvptError
from mvpt.io.video import write_mp4
from mvpt.job import load_job
from mvpt.observers import Observer, rig_frames
from mvpt.scene.animation import (
    Animation,
    CameraKey,
    CameraPath,
    Keyframe,
    MeshSequence,
    Track,
    parse_animation,
)
from mvpt.scene.builtin import get_builtin
from mvpt.scene.loader import load_scene


def rotation_angle(m: np.ndarray) -> float:
    """Angle in degrees of the rotation part of a 4x4 (trace = 1 + 2 cos a)."""
    return math.degrees(math.acos(np.clip((np.trace(m[:3, :3]) - 1) / 2, -1, 1)))


def bbox(scene, sid: str) -> tuple[np.ndarray, np.ndarray]:
    shape = next(s for s in scene.shapes() if s.id() == sid)
    b = shape.bbox()
    return np.array(b.min, float), np.array(b.max, float)


# --- interpolation -----------------------------------------------------------


def test_linear_translation_mid_time_and_clamping():
    tr = Track("a", (Keyframe(0.0), Keyframe(2.0, translate=(1.0, 2.0, -4.0))))
    np.testing.assert_allclose(tr.transform(1.0)[:3, 3], [0.5, 1.0, -2.0])
    np.testing.assert_allclose(tr.transform(-5.0), np.eye(4))
    np.testing.assert_allclose(tr.transform(9.0)[:3, 3], [1.0, 2.0, -4.0])


def test_slerp_half_turn_about_y_is_90_degrees_at_mid_time():
    tr = Track("a", (Keyframe(0.0), Keyframe(1.0, rotate=(0, 1, 0, 180))), interpolation="slerp")
    m = tr.transform(0.5)
    assert rotation_angle(m) == pytest.approx(90.0)
    np.testing.assert_allclose(
        m[:3, :3], np.array(mi.ScalarTransform4f().rotate([0, 1, 0], 90).matrix)[:3, :3], atol=1e-6
    )
    assert rotation_angle(tr.transform(3.0)) == pytest.approx(180.0)


def test_rotation_and_scale_about_the_pivot():
    tr = Track(
        "a",
        (Keyframe(0.0, rotate=(0, 0, 1, 90), scale=(2, 2, 2)),),
        pivot=(1.0, 0.0, 0.0),
    )
    m = tr.transform(0.0)
    np.testing.assert_allclose(m @ [1, 0, 0, 1], [1, 0, 0, 1], atol=1e-12)  # pivot stays
    np.testing.assert_allclose(m @ [2, 0, 0, 1], [1, 2, 0, 1], atol=1e-12)


def test_keys_out_of_order_and_unknown_interpolation():
    with pytest.raises(MvptError, match=r"keys\[1\]\.t"):
        Track("a", (Keyframe(1.0), Keyframe(1.0)))
    with pytest.raises(MvptError, match=r"animation\[0\]\.keys\[2\]\.t: .*increase"):
        parse_animation([{"id": "a", "keys": [{"t": 0}, {"t": 1}, {"t": 0.5}]}], "job.toml")
    with pytest.raises(MvptError, match=r"animation\[0\]\.interpolation: unknown"):
        parse_animation([{"id": "a", "interpolation": "cubic", "keys": [{"t": 0}]}], None)
    with pytest.raises(MvptError, match=r"animation\[0\]\.keys\[0\]\.rotate"):
        parse_animation([{"id": "a", "keys": [{"t": 0, "rotate": [0, 1, 0]}]}], None)
    with pytest.raises(MvptError, match=r"animation\[0\]\.keys\[0\]\.translate\[1\]"):
        parse_animation([{"id": "a", "keys": [{"t": 0, "translate": [0, "x", 0]}]}], None)


def test_camera_path_interpolation():
    base = Observer("cam", origin=(0, 0, 4), target=(0, 0, 0), fov=40, width=32, height=16)
    path = CameraPath(
        (
            CameraKey(0.0, origin=(0, 0, 4), target=(0, 0, 0)),
            CameraKey(1.0, origin=(2, 0, 4), target=(1, 0, 0), fov=60),
        )
    )
    cam = path.at(base, 0.5)
    assert cam.origin == (1.0, 0.0, 4.0) and cam.target == (0.5, 0.0, 0.0)
    assert cam.fov == pytest.approx(50.0) and (cam.width, cam.height) == (32, 16)
    assert path.at(base, 7.0).origin == (2.0, 0.0, 4.0)
    frames = rig_frames(base, 3, fps=2.0, shutter=1.0, camera_path=lambda t: path.at(base, t))
    assert [f.origin[0] for f in frames] == pytest.approx([0.5, 1.5, 2.0])


def test_time_range_and_is_static():
    assert Animation().time_range() is None and Animation().is_static
    cam = CameraPath((CameraKey(-1.0, (0, 0, 1), (0, 0, 0)),))
    a = Animation(tracks=(Track("a", (Keyframe(0.0), Keyframe(2.0))),), camera=cam)
    assert a.time_range() == (-1.0, 2.0) and not a.is_static
    assert Animation(camera=cam).is_static


# --- binding to scenes ----------------------------------------------------------


def test_builtin_moving_cubes_translate_rotate_and_restore():
    loaded = load_scene("cornell-moving-cubes")
    anim = loaded.animation
    assert get_builtin("cornell-moving-cubes").animation is not None
    assert anim is not None and anim.time_range() == (0.0, 1.0)
    scene = loaded.scene
    params = mi.traverse(scene)
    v0 = np.array(params["cube-translating.vertex_positions"])
    r0 = np.array(params["cube-rotating.vertex_positions"])
    n0 = np.array(params["cube-rotating.vertex_normals"])
    lo0, hi0 = bbox(scene, "cube-translating")
    centre0 = sum(bbox(scene, "cube-rotating")) / 2

    ray = mi.Ray3f(mi.Point3f(0.0, 0.5, 0.5), mi.Vector3f(0, -1, 0))
    assert np.array(scene.ray_intersect(ray).t)[0] == pytest.approx(1.5)  # the floor
    bound = anim.bind(scene)
    bound.set_time(0.5)
    lo, hi = bbox(scene, "cube-translating")
    np.testing.assert_allclose(lo - lo0, [0.6, 0, 0], atol=1e-5)
    np.testing.assert_allclose(hi - hi0, [0.6, 0, 0], atol=1e-5)
    np.testing.assert_allclose(sum(bbox(scene, "cube-rotating")) / 2, centre0, atol=1e-5)
    assert not np.allclose(np.array(params["cube-rotating.vertex_positions"]), r0, atol=1e-3)
    assert bound.seconds_spent() > 0
    # The acceleration structure follows: the same ray now hits the moved cube.
    assert np.array(scene.ray_intersect(ray).t)[0] == pytest.approx(1.0)  # cube top, y = -0.5

    bound.restore()
    assert np.array_equal(np.array(params["cube-translating.vertex_positions"]), v0)
    assert np.array_equal(np.array(params["cube-rotating.vertex_positions"]), r0)
    assert np.array_equal(np.array(params["cube-rotating.vertex_normals"]), n0)


def test_unknown_id_lists_the_known_ids():
    scene = load_scene("cornell-moving-cubes").scene
    anim = Animation(tracks=(Track("cube-jumping", (Keyframe(0.0),)),))
    with pytest.raises(MvptError, match="cube-jumping") as e:
        anim.bind(scene)
    assert "cube-rotating" in str(e.value) and "cube-translating" in str(e.value)
    assert e.value.key == "animation[0].id"


def test_rectangle_emitter_to_world_track():
    T = mi.ScalarTransform4f
    scene = mi.load_dict(
        {
            "type": "scene",
            "light": {
                "type": "rectangle",
                "to_world": T().translate([0, 1, 0]).rotate([1, 0, 0], 90).scale(0.2),
                "emitter": {"type": "area", "radiance": {"type": "rgb", "value": 1.0}},
            },
        }
    )
    params = mi.traverse(scene)
    m0 = np.array(params["light.to_world"].matrix)
    lo0, hi0 = bbox(scene, "light")
    anim = Animation(tracks=(Track("light", (Keyframe(0.0), Keyframe(1.0, (0.0, 0.0, 2.0)))),))
    bound = anim.bind(scene)
    bound.set_time(0.25)
    lo, hi = bbox(scene, "light")
    np.testing.assert_allclose(lo - lo0, [0, 0, 0.5], atol=1e-6)
    np.testing.assert_allclose(hi - hi0, [0, 0, 0.5], atol=1e-6)
    # The area emitter samples positions on the moved shape.
    it = dr.zeros(mi.SurfaceInteraction3f)
    ds, _ = scene.emitters()[0].sample_direction(it, mi.Point2f(0.5, 0.5))
    np.testing.assert_allclose(np.array(ds.p).ravel(), [0, 1, 0.5], atol=1e-5)
    bound.restore()
    assert np.array_equal(np.array(params["light.to_world"].matrix), m0)


def _write_obj(path, vertices, faces):
    lines = [f"v {x} {y} {z}" for x, y, z in vertices]
    lines += ["f " + " ".join(str(i + 1) for i in f) for f in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_mesh_sequence_halfway_and_topology_mismatch(tmp_path):
    tri = [(0, 0, 0), (1, 0, 0), (0, 1, 0)]
    a = _write_obj(tmp_path / "a.obj", tri, [(0, 1, 2)])
    b = _write_obj(tmp_path / "b.obj", [(x, y, 2.0) for x, y, _ in tri], [(0, 1, 2)])
    quad = _write_obj(tmp_path / "q.obj", tri + [(1, 1, 0)], [(0, 1, 2), (1, 3, 2)])
    scene = mi.load_dict({"type": "scene", "cloth": {"type": "obj", "filename": str(a)}})
    params = mi.traverse(scene)
    v0 = np.array(params["cloth.vertex_positions"])

    anim = Animation(meshes=(MeshSequence("cloth", (str(a), str(b)), (0.0, 1.0)),))
    bound = anim.bind(scene)
    bound.set_time(0.5)
    z = np.array(params["cloth.vertex_positions"]).reshape(-1, 3)[:, 2]
    np.testing.assert_allclose(z, 1.0)
    bound.set_time(5.0)
    np.testing.assert_allclose(np.array(params["cloth.vertex_positions"]).reshape(-1, 3)[:, 2], 2.0)
    bound.restore()
    assert np.array_equal(np.array(params["cloth.vertex_positions"]), v0)

    bad = Animation(meshes=(MeshSequence("cloth", (str(a), str(quad)), (0.0, 1.0)),))
    with pytest.raises(MvptError, match=r"q\.obj has 4 vertices .* 3 vertices") as e:
        bad.bind(scene)
    assert e.value.key == "deform[0].files[1]"

    with pytest.raises(MvptError, match=r"deform\[0\]\.times: has 1 times for 2 files"):
        parse_animation(
            {"deform": [{"id": "c", "files": ["a.obj", "b.obj"], "times": [0]}]},
            str(tmp_path / "job.toml"),
        )
    with pytest.raises(MvptError, match=r"deform\[0\]\.files\[1\]: mesh file .*nope\.obj"):
        parse_animation(
            {"deform": [{"id": "c", "files": ["a.obj", "nope.obj"], "times": [0, 1]}]},
            str(tmp_path / "job.toml"),
        )


# --- job files and MP4 --------------------------------------------------------


def test_load_job_with_animation(tmp_path):
    _write_obj(tmp_path / "c0.obj", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)])
    _write_obj(tmp_path / "c1.obj", [(0, 0, 1), (1, 0, 1), (0, 1, 1)], [(0, 1, 2)])
    job_file = tmp_path / "job.toml"
    job_file.write_text(
        """
scene = "cornell-moving-cubes"
rig = "frames:24:24"

[[animation]]
id = "cube-translating"
interpolation = "linear"
keys = [ { t = 0.0, translate = [0, 0, 0] }, { t = 1.0, translate = [0.8, 0, 0] } ]

[[animation]]
id = "cube-rotating"
interpolation = "slerp"
keys = [ { t = 0.0, rotate = [0, 1, 0, 0] }, { t = 1.0, rotate = [0, 1, 0, 180] } ]

[[deform]]
id = "cloth"
files = ["c0.obj", "c1.obj"]
times = [0.0, 1.0]

[[camera_path]]
t = 0.0
origin = [0, 0, 3.9]
target = [0, 0, 0]

[[camera_path]]
t = 1.0
origin = [0.5, 0, 3.9]
target = [0, 0, 0]
fov = 30
"""
    )
    anim = load_job(job_file).animation
    assert [t.id for t in anim.tracks] == ["cube-translating", "cube-rotating"]
    assert anim.tracks[1].interpolation == "slerp"
    assert anim.tracks[0].transform(0.5)[0, 3] == pytest.approx(0.4)
    assert anim.meshes[0].files == (str(tmp_path / "c0.obj"), str(tmp_path / "c1.obj"))
    assert anim.camera.keys[1].fov == 30.0
    assert load_job(job_file).animation == anim

    job_file.write_text(
        'scene = "cornell-box"\n[[animation]]\nid = "x"\nkeys = [ { t = 0.0, spin = 3 } ]\n'
    )
    with pytest.raises(MvptError, match=r"animation\[0\]\.keys\[0\]\.spin: unknown key"):
        load_job(job_file)


@pytest.mark.parametrize("size", [(16, 24), (15, 21)])
def test_mp4_round_trip(tmp_path, size):
    import imageio

    h, w = size
    frames = [np.full((h, w, 3), i / 5.0, np.float32) for i in range(6)]
    path = write_mp4(tmp_path / "out" / "movie.mp4", frames, fps=24)
    reader = imageio.get_reader(path, format="FFMPEG")
    try:
        assert reader.count_frames() == 6
        first = reader.get_data(0)
        assert first.shape == (h + h % 2, w + w % 2, 3)
        assert reader.get_meta_data()["fps"] == pytest.approx(24.0)
    finally:
        reader.close()
