"""Settings declared once: job keys, checks, flags and docs/options.md all follow
the declarations in mvpt.settings (and the Job's in mvpt.job)."""

import dataclasses

import pytest
from typer.testing import CliRunner

import mvpt
from mvpt.cli import app
from mvpt.errors import MvptError
from mvpt.job import Job, load_job
from mvpt.observers import Observer, Rig, open_together
from mvpt.options_doc import DOC, options_table
from mvpt.settings import MultiviewSettings, RenderSettings, specs


def test_docs_options_md_is_current():
    assert DOC.read_text() == options_table(), "regenerate: python -m mvpt.options_doc"


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    return repr(value)


#: Valid values of the string options that have no choices but a syntax.
_STRINGS = {"aov": "depth,alpha"}


def _given(spec):
    """A value of the declared type for a job file: the default, else a valid one."""
    if spec.default is not None:
        return spec.default
    lowest = spec.option.min if spec.option.min is not None else 1
    text = _STRINGS.get(spec.name) or (spec.option.choices or ("x",))[-1]
    return {bool: True, int: int(lowest), float: 0.5, str: text}[spec.kind]


def test_every_declared_key_is_read_from_a_job_file(tmp_path):
    render = [s for s in specs(RenderSettings) if s.option.toml and s.kind is not MultiviewSettings]
    lines = ["[render]"]
    lines += [
        f"{s.name} = {_toml(_given(s))}"
        for s in render
        if s.name not in ("spp", "target_error", "adaptive")
    ]
    lines += ["target_error = 0.5", "adaptive = true", "[render.multiview]"]
    lines += [f"{s.name} = {_toml(s.default)}" for s in specs(MultiviewSettings)]
    path = tmp_path / "job.toml"
    path.write_text("\n".join(lines) + "\n")
    settings = load_job(path).settings
    assert settings.multiview == MultiviewSettings()
    assert settings.time == 0.5 and settings.target_error == 0.5


@pytest.mark.parametrize(
    "cls, prefix", [(RenderSettings, "render."), (MultiviewSettings, "render.multiview.")]
)
def test_bounds_and_choices_come_from_the_declarations(tmp_path, cls, prefix):
    table = "[render]\n" if cls is RenderSettings else "[render.multiview]\n"
    for spec in specs(cls):
        o = spec.option
        if not o.toml or spec.kind is MultiviewSettings:
            continue
        bad = None
        if o.choices:
            bad = '"nonesuch"'
        elif o.min is not None:
            bad = repr(type(spec.default or 1)(o.min - 1))
        elif o.above is not None:
            bad = repr(float(o.above))
        if bad is None:
            continue
        path = tmp_path / f"{spec.name}.toml"
        path.write_text(f"{table}{spec.name} = {bad}\n")
        with pytest.raises(MvptError) as info:
            load_job(path)
        assert info.value.key == prefix + spec.name, str(info.value)
        assert str(info.value).startswith(f"{path}: {prefix}{spec.name}: ")


def test_unknown_key_has_a_did_you_mean(tmp_path):
    path = tmp_path / "job.toml"
    path.write_text("[render.multiview]\nfused_max_member = 3\n")
    with pytest.raises(MvptError, match="did you mean 'fused_max_members'"):
        load_job(path)


def test_every_flag_is_in_the_help():
    text = CliRunner().invoke(app, ["render", "--help"]).stdout
    for cls in (Job, RenderSettings, MultiviewSettings):
        for spec in specs(cls):
            if spec.option.cli:
                assert spec.flag in text, spec.flag
    assert text.index("Tuning and study options:") < text.index("Multi-view study switches:")
    assert text.index("--spp N") < text.index("Tuning and study options:")
    assert text.index("--film-strata") > text.index("Tuning and study options:")


def test_multiview_parsed_once_into_settings():
    s = RenderSettings(method="multiview", multiview={"fused_max_members": 0})
    assert s.multiview == MultiviewSettings(fused_max_members=0)
    assert MultiviewSettings.from_dict(s.multiview) is s.multiview
    assert s.multiview.fused_max_members == 0
    assert dataclasses.asdict(s.multiview)["weights"] == "unbiased"
    with pytest.raises(MvptError) as info:
        RenderSettings(multiview={"fused_max_members": -1})
    assert info.value.key == "render.multiview.fused_max_members"
    with pytest.raises(MvptError, match="known keys"):
        RenderSettings(multiview={"radius": 1})


def test_with_overrides_takes_multiview_switches():
    job = Job(settings=RenderSettings(multiview={"share": False}))
    new = job.with_overrides(weights="paper", spp=4)
    assert new.settings.multiview == MultiviewSettings(share=False, weights="paper")
    assert job.settings.multiview == MultiviewSettings(share=False)


def test_the_rig_is_parsed_once(monkeypatch):
    job = Job(rig="stereo:0.065").validate()
    rig = job.parsed_rig()
    assert isinstance(rig, Rig) and rig.args == (0.065, None)
    monkeypatch.setattr(Rig, "parse", None)  # a second parse would fail
    assert job.parsed_rig() is rig
    base = Observer(name="cam", origin=(0.0, 0.0, 1.0), target=(0.0, 0.0, 0.0))
    assert [o.name for o in rig.build(base)] == ["cam-left", "cam-right"]


def _obs(t0, t1, name="o"):
    return Observer(name=name, origin=(0.0, 0.0, 1.0), target=(0.0, 0.0, 0.0), t0=t0, t1=t1)


def test_open_together():
    assert open_together([_obs(0, 1), _obs(0, 1)])
    assert open_together([_obs(0, 1), _obs(0.5, 2)])
    assert open_together([_obs(0, 0), _obs(0, 0)])  # two still views at one instant
    assert not open_together([_obs(0, 1)])
    assert not open_together([_obs(0, 1), _obs(1, 2)])  # they only touch
    assert not open_together([_obs(i / 24, (i + 0.5) / 24) for i in range(3)])


def test_auto_resolves_by_the_shutters():
    stereo = [_obs(0, 1, "a"), _obs(0, 1, "b")]
    assert RenderSettings().for_observers(stereo).method == "multiview"
    assert RenderSettings().for_observers(stereo).method_asked == "auto"
    assert RenderSettings().for_observers(stereo[:1]).method == "independent"
    assert RenderSettings(method="independent").for_observers(stereo).method == "independent"


@pytest.mark.parametrize(
    "rig, method", [("stereo:0.065", "multiview"), ("frames:3:24:0.5", "independent")]
)
def test_render_method_auto(rig, method):
    job = Job(scene="cornell-box", rig=rig, resolution=(8, 8))
    job.settings.spp = 1
    stats = mvpt.render(job, progress=False).stats
    assert (stats["method"], stats["method_asked"]) == (method, "auto")
    assert ("multiview" in stats) == (method == "multiview")
