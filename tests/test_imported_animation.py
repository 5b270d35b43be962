"""Imported animation tracks (MatrixTrack, VertexTrack, CameraTrack) posing a scene."""

from __future__ import annotations

import numpy as np
import pytest

from mvpt.errors import MvptError
from mvpt.observers import Observer
from mvpt.scene.animation import Animation, CameraTrack, MatrixTrack, VertexTrack


@pytest.fixture
def quad_scene():
    import mitsuba as mi

    from mvpt.backend import set_backend

    set_backend("llvm")
    return mi.load_dict(
        {"type": "scene", "quad": {"type": "cube", "id": "quad"}, "ball": {"type": "sphere"}}
    )


def _positions(scene, sid="quad"):
    import mitsuba as mi

    return np.array(mi.traverse(scene)[f"{sid}.vertex_positions"]).reshape(-1, 3)


def _translation(x):
    m = np.eye(4)
    m[0, 3] = x
    return m


def test_matrix_track_moves_by_motion_relative_to_rest(quad_scene):
    rest = _translation(1.0)  # the loaded vertices were moved by +1 in x
    track = MatrixTrack("quad", lambda t: _translation(1.0 + 2.0 * t), rest, (0.0, 1.0))
    before = _positions(quad_scene)
    bound = Animation(imported=(track,)).bind(quad_scene)
    bound.set_time(0.5)  # M(t) rest^-1 = translate(+1)
    np.testing.assert_allclose(_positions(quad_scene), before + [1.0, 0, 0], atol=1e-6)
    bound.set_time(0.0)
    np.testing.assert_allclose(_positions(quad_scene), before, atol=1e-6)
    bound.restore()
    np.testing.assert_array_equal(_positions(quad_scene), before)


def test_vertex_track_then_matrix_track(quad_scene):
    before = _positions(quad_scene)
    bent = VertexTrack("quad", lambda t: before * (1.0 + t), (0.0, 1.0))
    moved = MatrixTrack("quad", lambda t: _translation(t), np.eye(4), (0.0, 1.0))
    anim = Animation(imported=(bent, moved))
    assert not anim.is_static and anim.time_range() == (0.0, 1.0)
    bound = anim.bind(quad_scene)
    bound.set_time(1.0)
    np.testing.assert_allclose(_positions(quad_scene), before * 2.0 + [1.0, 0, 0], atol=1e-6)
    bound.restore()


def test_imported_track_errors(quad_scene):
    wrong = VertexTrack("quad", lambda t: np.zeros((3, 3)), (0.0,))
    with pytest.raises(MvptError, match="gives"):
        Animation(imported=(wrong,)).bind(quad_scene).set_time(0.0)
    with pytest.raises(MvptError, match="no shape"):
        Animation(imported=(MatrixTrack("nope", np.eye, np.eye(4), (0.0,)),)).bind(quad_scene)
    with pytest.raises(MvptError, match="increase"):
        VertexTrack("quad", lambda t: None, (1.0, 0.0))


def test_camera_track_poses_the_base_camera():
    base = Observer(name="cam", origin=(0, 0, 5), target=(0, 0, 0), fov=40.0)
    track = CameraTrack(lambda t: ((t, 0, 5), (t, 0, 0), (0, 1, 0), None), (0.0, 2.0))
    posed = track.at(base, 1.5)
    assert posed.origin == (1.5, 0.0, 5.0) and posed.fov == 40.0 and posed.name == "cam"
    assert Animation(camera=track).time_range() == (0.0, 2.0)
    assert Animation(camera=track).is_static
