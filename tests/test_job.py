"""Job files: parsing, overrides and one-line errors that name the key."""

from pathlib import Path

import pytest

from mvpt.errors import MvptError
from mvpt.job import Job, MultiviewSettings, RenderSettings, load_job, parse_resolution
from mvpt.observers import Observer, validate_observers

GOOD = """\
scene = "cornell-glossy"
rig = "grid:3x3:0.05"
resolution = [128, 96]
out = "out/grid"

[params]
spp = "64"
scale = 2.5

[render]
method = "independent"
spp = 64
max_depth = 6
seed = 3
sampler = "stratified"
backend = "llvm"

[render.multiview]
weights = "paper"
"""


def write(tmp_path: Path, text: str, name: str = "job.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def error_of(tmp_path: Path, text: str) -> MvptError:
    path = write(tmp_path, text)
    with pytest.raises(MvptError) as info:
        load_job(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(str(path))
    return info.value


def test_valid_job_parses(tmp_path):
    job = load_job(write(tmp_path, GOOD))
    assert job.scene == "cornell-glossy"
    assert job.rig == "grid:3x3:0.05"
    assert job.resolution == (128, 96)
    assert Path(job.out) == tmp_path / "out" / "grid"
    assert job.params == {"spp": "64", "scale": "2.5"}
    assert job.observers is None
    s = job.settings
    assert (s.method, s.spp, s.time, s.max_depth, s.seed) == ("independent", 64, None, 6, 3)
    assert (s.sampler, s.backend) == ("stratified", "llvm")
    assert s.multiview == MultiviewSettings(weights="paper")


def test_minimal_job_uses_defaults(tmp_path):
    job = load_job(write(tmp_path, 'scene = "cornell-box"\n'))
    assert job == Job(scene="cornell-box")


def test_time_budget_and_string_resolution(tmp_path):
    job = load_job(write(tmp_path, 'resolution = "64x32"\n[render]\ntime = 30\n'))
    assert job.resolution == (64, 32)
    assert job.settings.time == 30.0


def test_xml_scene_is_relative_to_the_job_file(tmp_path):
    (tmp_path / "scenes").mkdir()
    (tmp_path / "scenes" / "room.xml").write_text("<scene version='3.0.0'/>")
    job = load_job(write(tmp_path, 'scene = "scenes/room.xml"\n'))
    assert Path(job.scene) == tmp_path / "scenes" / "room.xml"
    assert job.scene_stem == "room"


def test_missing_xml_scene(tmp_path):
    err = error_of(tmp_path, 'scene = "scenes/nowhere.xml"\n')
    assert err.key == "scene" and "does not exist" in str(err)


def test_explicit_observers(tmp_path):
    text = """\
[[observers]]
name = "left"
origin = [-0.1, 0, 3.9]
target = [0, 0, 0]
fov = 40
width = 64
height = 48
aperture_radius = 0.01
focus_distance = 3.9
t0 = 0
t1 = 0.5
pixel_filter = "gaussian"
filter_stddev = 0.4
sample_border = false

[[observers]]
origin = [0.1, 0, 3.9]
target = [0, 0, 0]
"""
    job = load_job(write(tmp_path, text))
    left, second = job.observers
    assert left == Observer(
        name="left",
        origin=(-0.1, 0.0, 3.9),
        target=(0.0, 0.0, 0.0),
        fov=40.0,
        width=64,
        height=48,
        aperture_radius=0.01,
        focus_distance=3.9,
        t0=0.0,
        t1=0.5,
        pixel_filter="gaussian",
        filter_stddev=0.4,
        sample_border=False,
    )
    assert second.name == "view1"


OBS = '[[observers]]\nname = "a"\norigin = [0, 0, 1]\ntarget = [0, 0, 0]\n'


@pytest.mark.parametrize(
    "text, key, words",
    [
        ('scene = "cornell-box"\n[render]\nspq = 3\n', "render.spq", ["known keys", "spp"]),
        ('scnee = "cornell-box"\n', "scnee", ["known keys", "scene"]),
        (OBS + "fvo = 3\n", "observers[0].fvo", ["known keys", "fov"]),
        ("[render]\nspp = '64'\n", "render.spp", ["whole number"]),
        ("[render]\nspp = 0\n", "render.spp", [">= 1"]),
        ("[render]\nspp = 4\ntime = 2.0\n", "render.time", ["not both"]),
        ("[render]\ntime = -1.0\n", "render.time", ["> 0"]),
        ("[render]\nmethod = 'fast'\n", "render.method", ["independent", "multiview"]),
        ("[render]\nsampler = 'sobol'\n", "render.sampler", ["multijitter"]),
        ("[render]\nbackend = 'metal'\n", "render.backend", ["llvm", "cuda"]),
        ("[render]\nmultiview = 3\n", "render.multiview", ["table"]),
        ("render = 3\n", "render", ["table"]),
        ('resolution = "0x64"\n', "resolution", ["empty"]),
        ('resolution = "big"\n', "resolution", ["WxH"]),
        ("resolution = [64]\n", "resolution", ["WxH"]),
        ('scene = "cornell-bx"\n', "scene", ["unknown scene", "cornell-box"]),
        ("scene = 3\n", "scene", ["string"]),
        ('rig = "spiral:3"\n', "rig", ["unknown rig", "grid:NxM:SPACING"]),
        ('rig = "grid:3:0.05"\n', "rig", ["NxM"]),
        ("[params]\nx = [1]\n", "params.x", ["string"]),
        (OBS + "fov = 0\n", "observers[0].fov", ["(0, 180)"]),
        (OBS + "fov = 180\n", "observers[0].fov", ["(0, 180)"]),
        (OBS + "fov = -5\n", "observers[0].fov", ["(0, 180)"]),
        (OBS + "fov = 'wide'\n", "observers[0].fov", ["number"]),
        (OBS + "aperture_radius = -0.1\n", "observers[0].aperture_radius", [">= 0"]),
        (OBS + "width = 0\n", "observers[0].resolution", ["empty"]),
        (OBS + "up = [0, 1]\n", "observers[0].up", ["three numbers"]),
        (OBS + "up = [0, 0, 1]\n", "observers[0].up", ["parallel"]),
        (OBS + "t0 = 1\nt1 = 0\n", "observers[0].shutter", ["before"]),
        (OBS + "principal_point = [3]\n", "observers[0].principal_point", ["two numbers"]),
        (OBS + "pixel_filter = 'mitchell'\n", "observers[0].pixel_filter", ["gaussian"]),
        (OBS + "filter_stddev = 3\n", "observers[0].filter_stddev", ["(0, 1.0]"]),
        (OBS + "sample_border = 1\n", "observers[0].sample_border", ["true or false"]),
        (OBS + "principal_point = [3, 'a']\n", "observers[0].principal_point[1]", ["number"]),
        ('rig = "stereo:0.1"\ntarget = [0, 0, 0]\n', "target", ["has none"]),
        ('rig = "orbit:3:90"\ntarget = "0,0"\n', "target", ["X,Y,Z"]),
        ('[[observers]]\nname = "a"\ntarget = [0, 0, 0]\n', "observers[0].origin", ["missing"]),
        (OBS + OBS, "observers[1].name", ["twice"]),
        ("observers = []\n", "observers", ["empty"]),
        ('rig = "single"\n' + OBS, "rig", ["not both"]),
    ],
)
def test_bad_input_names_the_key(tmp_path, text, key, words):
    err = error_of(tmp_path, text)
    assert err.key == key, str(err)
    assert f"{key}: " in str(err)
    for word in words:
        assert word in str(err)


def test_toml_syntax_error_has_a_line_number(tmp_path):
    err = error_of(tmp_path, 'scene = "cornell-box"\n\n[render\nspp = 3\n')
    assert err.source == f"{tmp_path / 'job.toml'}:3"
    assert str(err).startswith(f"{tmp_path / 'job.toml'}:3: ")
    assert "(at line" not in str(err)


def test_missing_job_file(tmp_path):
    with pytest.raises(MvptError, match="not found"):
        load_job(tmp_path / "nope.toml")


def test_observer_principal_point(tmp_path):
    job = load_job(write(tmp_path, OBS + "principal_point = [100, 120.5]\n"))
    assert job.observers[0].principal_point == (100.0, 120.5)
    # A resolution override keeps it at the same place relative to the film.
    job = load_job(
        write(tmp_path, 'resolution = "128x64"\n' + OBS + "principal_point = [64, 32]\n")
    )
    from mvpt.api import resolve_observers

    (obs,) = resolve_observers(job, [])
    assert (obs.width, obs.height, obs.principal_point) == (128, 64, (32.0, 8.0))


def test_resolution_override_fixes_observer_film(tmp_path):
    job = load_job(write(tmp_path, 'resolution = "32x32"\n' + OBS))
    assert job.resolution == (32, 32)


def test_parse_resolution():
    assert parse_resolution("256x128") == (256, 128)
    assert parse_resolution(" 64 X 64 ") == (64, 64)
    assert parse_resolution([3, 4]) == (3, 4)
    assert parse_resolution((3, 4)) == (3, 4)
    for bad in ("0x64", "64x0", "64", "ax b", [1.5, 2], [True, 2], [1, 2, 3], None, 64):
        with pytest.raises(MvptError) as info:
            parse_resolution(bad)
        assert info.value.key == "resolution"


def test_validate_observers_empty():
    with pytest.raises(MvptError, match="no observers") as info:
        validate_observers([])
    assert info.value.key == "rig"


def test_with_overrides_returns_a_copy():
    job = Job(scene="cornell-box", params={"a": "1"}, settings=RenderSettings(spp=4))
    new = job.with_overrides(
        spp=32, method="multiview", rig="stereo:0.065", resolution="64x32", params={"b": 2}
    )
    assert new.settings.spp == 32 and new.settings.method == "multiview"
    assert new.rig == "stereo:0.065" and new.resolution == (64, 32)
    assert new.params == {"a": "1", "b": "2"}
    # the original is untouched
    assert job.settings.spp == 4 and job.settings.method == "auto"
    assert job.rig is None and job.params == {"a": "1"}


def test_with_overrides_ignores_none_and_rejects_unknown():
    job = Job(scene="cornell-glossy", rig="single")
    assert job.with_overrides(scene=None, rig=None, spp=None) == job
    with pytest.raises(TypeError):
        job.with_overrides(spq=3)


def test_with_overrides_spp_beats_a_time_budget():
    job = Job(settings=RenderSettings(time=10.0))
    assert job.with_overrides(spp=8).settings.time is None
    assert job.with_overrides(time=5.0).settings.time == 5.0


def test_with_overrides_rig_replaces_explicit_observers():
    obs = [Observer(name="a", origin=(0, 0, 1), target=(0, 0, 0))]
    job = Job(observers=obs)
    assert job.with_overrides(rig="stereo:0.1").observers is None
    assert job.with_overrides(spp=2).observers == obs


def test_job_validate():
    assert Job(rig="grid:2x2:0.1").validate()
    with pytest.raises(MvptError) as info:
        Job(settings=RenderSettings(spp=0)).validate()
    assert info.value.key == "spp"
    with pytest.raises(MvptError) as info:
        Job(rig="orbit:0:90").validate()
    assert info.value.key == "rig"


def test_unknown_multiview_option_is_refused(tmp_path):
    path = tmp_path / "job.toml"
    path.write_text('[render]\nmethod = "multiview"\n[render.multiview]\nradius = 0.1\n')
    with pytest.raises(MvptError) as e:
        load_job(path)
    assert "render.multiview.radius" in str(e.value) and "share" in str(e.value)
