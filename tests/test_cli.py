"""The CLI, against a fake mvpt.api (no rendering here)."""

import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import mvpt
import mvpt.backend
from mvpt.cli import app
from mvpt.errors import MvptError
from mvpt.observers import RIG_SYNTAX

runner = CliRunner()


class FakeResult:
    def __init__(self, n: int, stats: dict):
        self.images = {f"view{i}": np.zeros((2, 2, 3), np.float32) for i in range(n)}
        self.stats = stats
        self.saved_to = None
        self.interrupted = False

    def save(self, out_dir) -> None:
        self.saved_to = str(out_dir)


@pytest.fixture
def fake_api(monkeypatch, tmp_path):
    """A fake mvpt.api that records its calls; set_backend is recorded too.  (In
    tmp_path: the render command creates its output folder before rendering.)"""
    monkeypatch.chdir(tmp_path)
    calls: dict = {"backend": []}
    api = types.ModuleType("mvpt.api")
    api.raises = None

    def render(job, progress=True, checkpoints=None, recipe=None):
        assert calls["backend"], "set_backend must be called before api.render"
        if api.raises is not None:
            raise api.raises
        calls["job"], calls["progress"] = job, progress
        calls["result"] = FakeResult(3, {"seconds": 1.5, "msamples_per_s": 12.5})
        return calls["result"]

    def render_demo(out_dir, progress=True):
        calls["demo"] = (out_dir, progress)
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        (Path(out_dir) / "stereo.png").write_text("x")
        return None

    api.render, api.render_demo = render, render_demo
    monkeypatch.setitem(sys.modules, "mvpt.api", api)
    monkeypatch.setattr(mvpt, "api", api, raising=False)
    monkeypatch.setattr(
        mvpt.backend, "set_backend", lambda name=None: calls["backend"].append(name) or "x"
    )
    calls["api"] = api
    return calls


def invoke(*args):
    return runner.invoke(app, list(args), prog_name="mvpt")


def assert_clean_error(result, *words):
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("mvpt: error: ")
    for word in words:
        assert word in lines[0]


def test_render_builtin_with_rig(fake_api, tmp_path):
    out = tmp_path / "o"
    r = invoke(
        "render", "--scene", "cornell-glossy", "--rig", "grid:3x3:0.05", "--spp", "8",
        "--resolution", "32x16", "--max-depth", "4", "--seed", "7", "--sampler", "stratified",
        "--out", str(out), "--quiet", "-D", "a=1", "--define", "b=x=y",
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    job = fake_api["job"]
    assert (job.scene, job.rig, job.resolution) == ("cornell-glossy", "grid:3x3:0.05", (32, 16))
    s = job.settings
    assert (s.spp, s.max_depth, s.seed, s.sampler, s.quiet) == (8, 4, 7, "stratified", True)
    assert job.params == {"a": "1", "b": "x=y"}
    assert fake_api["progress"] is False
    assert fake_api["result"].saved_to == str(out)
    assert r.stdout.strip() == f"wrote 3 views to {out} in 1.5 s (12.50 Msamples/s)"


def test_render_job_file_then_flags_override(fake_api, tmp_path):
    job_file = tmp_path / "job.toml"
    job_file.write_text(
        'scene = "cornell-box"\nrig = "stereo:0.065"\nout = "renders"\n'
        "[params]\nx = '1'\n[render]\nspp = 64\nmethod = 'independent'\n"
    )
    r = invoke("render", str(job_file), "--spp", "4", "-D", "y=2")
    assert r.exit_code == 0, r.output
    job = fake_api["job"]
    assert job.rig == "stereo:0.065" and job.settings.spp == 4
    assert job.params == {"x": "1", "y": "2"}
    assert fake_api["result"].saved_to == str(tmp_path / "renders")
    assert fake_api["progress"] is True


def test_render_default_out_is_scene_stem(fake_api, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "room.xml").write_text("<scene version='3.0.0'/>")
    r = invoke("render", "--scene", "room.xml", "--rig", "single")
    assert r.exit_code == 0, r.output
    assert fake_api["result"].saved_to.replace("\\", "/") == "out/room"


def test_render_takes_a_scene_file_where_the_job_file_goes(fake_api, tmp_path, monkeypatch):
    # `mvpt render room.xml`, as `mitsuba room.xml`: not parsed as TOML.
    monkeypatch.chdir(tmp_path)
    (tmp_path / "room.xml").write_text("<scene version='3.0.0'/>")
    r = invoke("render", "room.xml", "--rig", "single")
    assert r.exit_code == 0, r.output
    assert Path(fake_api["job"].scene).name == "room.xml"
    assert fake_api["result"].saved_to.replace("\\", "/") == "out/room"
    r = invoke("render", "room.xml", "--scene", "cornell-box")
    assert_clean_error(r, "--scene", "room.xml", "one of them")
    assert invoke("render", "cornell-glossy").exit_code == 0
    assert fake_api["job"].scene == "cornell-glossy"
    # The checkpoints' recipe stores it as the scene, so --resume finds it.
    from mvpt import cli

    options = {"scene": None, "spp": 4, "resume": None, "out": None}
    ctx = types.SimpleNamespace(obj={})
    _, recipe = cli._render_job(ctx, Path("cornell-glossy"), None, options)
    assert recipe["job_file"] is None and recipe["options"] == {"scene": "cornell-glossy", "spp": 4}


def test_render_backend_flag_is_applied_first(fake_api):
    assert invoke("render", "--backend", "cuda").exit_code == 0
    assert fake_api["backend"] == ["cuda"]
    assert fake_api["job"].settings.backend == "cuda"


def test_global_backend_flag(fake_api):
    assert invoke("--backend", "llvm", "render").exit_code == 0
    assert fake_api["backend"] == ["llvm"]


@pytest.mark.parametrize(
    "args, words",
    [
        (["--spp", "4", "--time", "2"], ["--spp", "--time", "not both"]),
        (["--rig", "spiral:3"], ["rig: ", "unknown rig 'spiral'", "grid:NxM:SPACING"]),
        (["--rig", "grid:3:0.05"], ["rig: ", "NxM"]),
        (["--scene", "cornell-bx"], ["scene: ", "unknown scene", "cornell-box"]),
        (["--scene", "missing.xml"], ["scene: ", "does not exist"]),
        (["--resolution", "0x64"], ["resolution: ", "empty"]),
        (["--resolution", "wide"], ["resolution: ", "WxH"]),
        (["--spp", "0"], ["spp: "]),
        (["--method", "fast"], ["method: ", "independent"]),
        (["--backend", "metal"], ["backend: ", "llvm"]),
        (["-D", "novalue"], ["-D: ", "NAME=VALUE"]),
    ],
)
def test_render_errors_are_one_clean_line(fake_api, args, words):
    r = invoke("render", *args)
    assert_clean_error(r, *words)
    assert "job" not in fake_api  # never reached the renderer


def test_render_job_file_errors(fake_api, tmp_path):
    bad_key = tmp_path / "a.toml"
    bad_key.write_text('scene = "cornell-box"\n[render]\nspq = 3\n')
    assert_clean_error(invoke("render", str(bad_key)), "render.spq", "known keys", str(bad_key))
    syntax = tmp_path / "b.toml"
    syntax.write_text('scene = "cornell-box"\n\n[render\n')
    assert_clean_error(invoke("render", str(syntax)), f"{syntax}:3: ")
    assert_clean_error(invoke("render", str(tmp_path / "none.toml")), "not found")


def test_render_reports_api_errors(fake_api):
    fake_api["api"].raises = MvptError("the multiview method is not available yet", key="method")
    r = invoke("render", "--method", "multiview")
    assert_clean_error(r, "method: the multiview method is not available yet")


def test_render_interrupted(fake_api):
    fake_api["api"].raises = KeyboardInterrupt()
    r = invoke("render")
    assert r.exit_code == 130
    assert "interrupted" in r.stderr and "Traceback" not in r.output


def test_scenes_lists_the_builtins():
    r = invoke("scenes")
    assert r.exit_code == 0
    lines = r.stdout.strip().splitlines()
    assert [line.split()[0] for line in lines] == [
        "cornell-box",
        "cornell-glossy",
        "cornell-moving-cubes",
    ]
    assert "Cornell box" in r.stdout


def test_demo(fake_api, tmp_path):
    out = tmp_path / "demo"
    r = invoke("demo", "--out", str(out))
    assert r.exit_code == 0, r.output
    assert fake_api["demo"] == (str(out), True)
    assert "stereo.png" in r.stdout


@pytest.mark.parametrize("command", ["render", "compare", "inspect", "demo", "scenes"])
def test_help_reads_as_text(command):
    # (A stray backslash of the help's source once opened 'mvpt compare --help'.)
    r = invoke(command, "--help")
    assert r.exit_code == 0, r.output
    assert not [line for line in r.stdout.splitlines() if line.strip().startswith("\\")]


def test_help_teaches_the_rig_syntax():
    for args in (["--help"], ["render", "--help"]):
        r = invoke(*args)
        assert r.exit_code == 0
        for syntax in RIG_SYNTAX.values():
            assert syntax in r.stdout, (args, syntax)
    top = invoke("--help").stdout
    assert "mvpt render --scene cornell-box --rig" in top
    assert "-D " in top and ".toml" in top
    render_help = invoke("render", "--help").stdout
    for flag in ("--spp N", "--time SECONDS", "--resolution WxH", "-D, --define NAME=VALUE"):
        assert flag in render_help


def test_python_m_mvpt_is_light():
    code = (
        "import sys, mvpt.cli; "
        "assert 'mitsuba' not in sys.modules and 'drjit' not in sys.modules, 'heavy import'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    r = subprocess.run(
        [sys.executable, "-m", "mvpt", "--help"], capture_output=True, text=True, check=True
    )
    assert r.stdout.startswith("Usage: mvpt ")
    r = subprocess.run([sys.executable, "-m", "mvpt", "render", "--rig", "spiral:3"],
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 2 and r.stderr.startswith("mvpt: error: rig: unknown rig")
    assert "Traceback" not in r.stderr


def test_render_study_flags_set_the_multiview_switches(fake_api):
    r = invoke("render", "--method", "multiview", "--weights", "paper", "--no-share", "-q")
    assert r.exit_code == 0, r.output
    mv = fake_api["job"].settings.multiview
    assert (mv.weights, mv.share, mv.unshared_paths) == ("paper", False, True)


def test_render_bad_switch_is_one_clean_line(fake_api):
    assert_clean_error(invoke("render", "--weights", "fair"), "render.multiview.weights", "paper")


@pytest.fixture
def fake_compare(monkeypatch, fake_api):
    import mvpt.compare

    calls = {}

    def compare(job, options, log=None):
        calls.update(job=job, options=options, log=log)
        return {"methods": {"path": {"label": "path", "rmse": 0.5}}}

    monkeypatch.setattr(mvpt.compare, "compare", compare)
    return calls


def test_compare_quiet_turns_the_log_off(fake_compare):
    r = invoke("compare", "--time", "2", "--rig", "stereo:0.065", "--quiet")
    assert r.exit_code == 0, r.output
    assert fake_compare["log"] is not None and fake_compare["log"]("x") is None
    assert fake_compare["options"].seconds == 2.0 and fake_compare["options"].curves is True
    assert fake_compare["job"].rig == "stereo:0.065"
    assert r.stdout.strip() == "path: RMSE 0.5"


def test_compare_logs_by_default(fake_compare):
    assert invoke("compare", "--time", "2").exit_code == 0
    assert fake_compare["log"] is None  # the compare code's own (stderr)
