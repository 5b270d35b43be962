"""Rig targets: rigs of an XML scene turn about the object the camera looks at.

A scene file's camera has a direction and no target point (its Observer's
target is one unit ahead); orbit, sphere, hemisphere, quilt and the off-axis
grid turn about (or frame the plane through) the thin lens's focus point, else
the first hit of the centre ray, else the scene's centre; ``target`` overrides
it, and stats.json records it (mvpt.scene.target, mvpt.api.rig_target).
"""

import json

import mitsuba as mi
import numpy as np
import pytest

import mvpt
from mvpt import api
from mvpt.camera import CameraArray
from mvpt.errors import MvptError
from mvpt.job import Job
from mvpt.observers import rig_orbit

#: A ball (radius 0.5) seen from 5 units, a small lamp above it, a dim sky.
CENTRE = np.array([0.3, 0.2, -0.1])
BALL = f"""
  <shape type="sphere" id="ball">
    <point name="center" x="{CENTRE[0]}" y="{CENTRE[1]}" z="{CENTRE[2]}"/>
    <float name="radius" value="0.5"/>
    <bsdf type="diffuse"/>
  </shape>
  <shape type="sphere">
    <point name="center" x="0" y="3" z="0"/><float name="radius" value="0.2"/>
    <emitter type="area"><rgb name="radiance" value="5"/></emitter>
  </shape>
  <emitter type="constant"><rgb name="radiance" value="0.2"/></emitter>"""


def _sensor(kind: str, target: str = "0.3, 0.2, -0.1") -> str:
    lens = (
        '<float name="aperture_radius" value="0.05"/><float name="focus_distance" value="{f}"/>'
        if kind == "thinlens"
        else ""
    )
    origin = np.array([1.5, 1.2, 4.6])
    lens = lens.format(f=np.linalg.norm(origin - CENTRE))  # focused on the ball's centre
    return f"""
  <sensor type="{kind}">
    <float name="fov" value="30"/>{lens}
    <transform name="to_world">
      <lookat origin="{", ".join(map(str, origin))}" target="{target}" up="0, 1, 0"/>
    </transform>
    <film type="hdrfilm">
      <integer name="width" value="16"/><integer name="height" value="12"/>
    </film>
  </sensor>"""


def _xml(tmp_path, sensor: str) -> str:
    path = tmp_path / "ball.xml"
    path.write_text(f'<scene version="3.0.0">{sensor}{BALL}\n</scene>\n')
    return str(path)


def _centre_hits(loaded, observers) -> np.ndarray:
    """Per view: whether the ray through its film centre hits the ball."""
    cams = CameraArray(observers)
    k = mi.UInt32(np.arange(len(observers)))
    film = mi.Point2f([o.width / 2 for o in observers], [o.height / 2 for o in observers])
    si = loaded.scene.ray_intersect(cams.sample_ray(k, film, mi.Point2f(0.5)))
    on_ball = np.abs(np.linalg.norm(np.array(si.p).T - CENTRE, axis=1) - 0.5) < 1e-3
    return np.array(si.is_valid()) & on_ball


@pytest.mark.parametrize("kind", ["perspective", "thinlens"])
def test_orbit_turns_about_the_object(tmp_path, kind):
    job = Job(scene=_xml(tmp_path, _sensor(kind)), rig="orbit:24:360")
    _, _, loaded, _, observers = api._load(job)
    target = loaded.rig_target
    assert target.how == ("focus distance" if kind == "thinlens" else "centre ray")
    if kind == "thinlens":
        assert np.allclose(target.point, CENTRE, atol=1e-4)
    else:  # the ball's surface, on the camera's side
        assert np.isclose(np.linalg.norm(np.asarray(target.point) - CENTRE), 0.5, atol=1e-4)
    assert len(observers) == 24 and all(o.target == target.point for o in observers)
    assert _centre_hits(loaded, observers).all()
    # The camera's own target (one unit ahead) as the pivot: most views miss the ball.
    assert _centre_hits(loaded, rig_orbit(loaded.cameras[0], 24, 360)).mean() < 0.5


@pytest.mark.parametrize("rig", ["sphere:16", "hemisphere:9", "quilt:5", "grid:3x2:0.2:offaxis"])
def test_rigs_frame_the_object(tmp_path, rig):
    """Every view of the rigs that turn about the target sees the ball in its centre."""
    job = Job(scene=_xml(tmp_path, _sensor("perspective")), rig=rig)
    _, _, loaded, _, observers = api._load(job)
    assert loaded.rig_target.how == "centre ray"
    assert _centre_hits(loaded, observers).all()


def test_target_overrides(tmp_path):
    given = (0.3, 0.7, -0.1)
    job = Job(scene=_xml(tmp_path, _sensor("thinlens")), rig="orbit:6:360")
    job = job.with_overrides(target="0.3, 0.7, -0.1")
    assert job.target == given
    _, _, loaded, _, observers = api._load(job)
    assert (loaded.rig_target.point, loaded.rig_target.how) == (given, "given")
    for o in observers:  # every camera looks at the given point
        assert o.target == given


def test_centre_ray_that_misses_turns_about_the_scene_centre(tmp_path):
    job = Job(scene=_xml(tmp_path, _sensor("perspective", target="5, 1.2, 4.6")), rig="orbit:4:90")
    _, _, loaded, _, _ = api._load(job)
    box = loaded.scene.bbox()
    assert loaded.rig_target.how == "scene centre"
    assert np.allclose(loaded.rig_target.point, np.asarray(box.center()))


def test_builtin_cameras_keep_their_target():
    _, _, loaded, _, observers = api._load(Job(scene="cornell-box", rig="orbit:3:20"))
    assert (loaded.rig_target.point, loaded.rig_target.how) == ((0.0, 0.0, 0.0), "camera target")
    assert api.rig_target(Job(scene="cornell-box", rig="grid:2x2:0.1"), loaded) is None


def test_stats_record_the_target(tmp_path):
    job = Job(scene=_xml(tmp_path, _sensor("perspective")), rig="orbit:2:40", resolution=(8, 8))
    job.settings.spp, job.settings.method, job.settings.quiet = 1, "independent", True
    result = mvpt.render(job)
    result.save(tmp_path / "out")
    stats = json.loads((tmp_path / "out" / "stats.json").read_text())
    assert stats["target"]["from"] == "centre ray"
    assert np.allclose(stats["target"]["point"], result.observers[0].target)
    plain = mvpt.render(job.with_overrides(rig="single"))
    assert "target" not in plain.stats


@pytest.mark.parametrize(
    "overrides, words",
    [
        ({"target": "1,2"}, "expected X,Y,Z"),
        ({"target": "1,a,2"}, "expected X,Y,Z"),
        ({"target": "1,inf,2"}, "expected X,Y,Z"),
        ({"target": "0,0,0", "rig": "stereo:0.1"}, "rig 'stereo:0.1' has none"),
        ({"target": "0,0,0"}, "without a rig"),
    ],
)
def test_target_errors(overrides, words):
    with pytest.raises(MvptError) as info:
        Job(scene="cornell-box").with_overrides(**overrides).validate()
    assert info.value.key == "target" and words in str(info.value)


def test_target_in_a_job_file(tmp_path):
    from mvpt.job import load_job

    path = tmp_path / "job.toml"
    path.write_text('scene = "cornell-box"\nrig = "sphere:8"\ntarget = [0, 0.5, 0]\n')
    assert load_job(path).target == (0.0, 0.5, 0.0)
    path.write_text('scene = "cornell-box"\nrig = "sphere:8"\ntarget = [0, 0.5]\n')
    with pytest.raises(MvptError, match="expected X,Y,Z") as info:
        load_job(path)
    assert info.value.key == "target"
