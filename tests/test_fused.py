"""The fused multi-view kernel is the staged one, laid out differently.

mvpt.integrators.fused traces a chunk in one kernel, each prefix's members in
straight-line code; mvpt.integrators.multiview in stages over pair lanes;
both schedule the steps of mvpt.integrators.estimator.
Without a selection roulette (the default) both draw the same samples in the
same order, so one seed gives the same image: every feature a chunk can
carry is rendered both ways and compared pixel by pixel (the unbiasedness
tests of test_multiview, test_adaptive and test_motion then cover both).
With a roulette their random streams differ: those cases are checked for
unbiasedness in each layout (test_multiview).
"""

from dataclasses import replace

import mitsuba as mi
import numpy as np
import pytest
from test_motion import _moving_cubes_frames
from test_multiview import CLOSED, RES, TIRE_CASE, _rig, _scene, closed_sphere

from mvpt.errors import MvptError
from mvpt.integrators import fused, multiview, render_job
from mvpt.job import MultiviewSettings, RenderSettings
from mvpt.scene.builtin import get_builtin
from mvpt.sharing.materials import MaterialTable

COUNTS = ("paths", "shareable_paths", "passed_cheap_tests", "visible", "contributions")


def _both(scene, observers, animation=None, **settings):
    """(images, stats) of one seed rendered fused, then in stages."""
    settings = {"sampler": "multijitter", **settings}
    out = []
    for limit in (64, 0):
        s = RenderSettings(
            method="multiview", seed=3, multiview={"fused_max_members": limit}, **settings
        )
        out.append(render_job(scene, list(observers), s, animation=animation))
    return out


def _assert_same(observers, fused_run, staged_run):
    (a, stats_a), (b, stats_b) = fused_run, staged_run
    assert stats_a["seconds_split"]["fused"] > 0 and stats_b["seconds_split"]["fused"] == 0
    for key in COUNTS:
        assert stats_a[key] == stats_b[key], key
    for o in observers:
        assert a[o.name].mean() > 0
        np.testing.assert_allclose(a[o.name], b[o.name], rtol=2e-4, atol=2e-6)


@pytest.mark.parametrize(
    "name, rig, res",
    [("cornell-box", "stereo:0.065", RES), ("cornell-glossy", "grid:3x3:0.05", RES), TIRE_CASE],
)
def test_fused_equals_staged(name, rig, res):
    """Diffuse members (one value per prefix), glossy ones (their own lobes),
    and textured twosided principled ones (the tire)."""
    observers = _rig(name, rig, res)
    _assert_same(observers, *_both(_scene(name), observers, spp=8))


#: The staged layout compacts its pair lanes to those that pass the cheap
#: tests where the chunk before had many failing: always, or never.
COMPACTION = pytest.mark.parametrize("compact_above", [-1.0, 2.0], ids=["compacted", "masked"])


@COMPACTION
def test_the_view_table_changes_no_image(monkeypatch, compact_above):
    """On a sphere rig, where the staged layout's view table (mvpt.sharing.cull)
    leaves out most pairs before the cheap tests: the same counts and images
    fused, staged with the table and staged testing every view; the lanes
    that fail the cheap tests compacted away or masked."""
    monkeypatch.setattr(multiview, "COMPACT_ABOVE_FAILING", compact_above)
    observers = closed_sphere(14, 16)
    fused_run, staged_run = _both(_scene(CLOSED), observers, spp=4)
    _assert_same(observers, fused_run, staged_run)
    assert staged_run[1]["culled_shifts"] > 0.3 * staged_run[1]["candidate_shifts"]
    s = RenderSettings(
        method="multiview",
        seed=3,
        sampler="multijitter",
        spp=4,
        multiview={"fused_max_members": 0, "view_cull": False},
    )
    untabled = render_job(_scene(CLOSED), list(observers), s)
    assert untabled[1]["culled_shifts"] == 0
    for key in COUNTS:
        assert untabled[1][key] == staged_run[1][key], key
    for o in observers:
        np.testing.assert_allclose(untabled[0][o.name], staged_run[0][o.name], rtol=2e-4, atol=2e-6)


def test_fused_equals_staged_with_lenses_filters_and_resolutions():
    base = replace(get_builtin("cornell-glossy").camera, width=32, height=32)
    observers = (
        replace(base, name="pinhole", pixel_filter="tent"),
        replace(
            base,
            name="gaussian",
            origin=(-0.05, 0, 3.9),
            target=(-0.05, 0, 0),
            width=20,
            pixel_filter="gaussian",
            filter_stddev=0.4,
            sample_border=False,
        ),  # fmt: skip
        replace(
            base,
            name="lens",
            origin=(0.06, 0, 3.9),
            target=(0.06, 0, 0),
            width=24,
            height=40,
            fov=50,
            aperture_radius=0.05,
            focus_distance=3.5,
        ),
    )
    _assert_same(observers, *_both(_scene("cornell-glossy"), observers, spp=8))


def test_fused_equals_staged_with_an_adaptive_map():
    observers = _rig("cornell-glossy", "stereo:0.065")
    runs = _both(_scene("cornell-glossy"), observers, spp=16, adaptive=True)
    _assert_same(observers, *runs)


@COMPACTION
def test_fused_equals_staged_in_motion_passes(monkeypatch, compact_above):
    """Time steps, shutters and merged coincident frames (two eyes x three
    frames; the view table lists observers whose shutter is closed at t)."""
    monkeypatch.setattr(multiview, "COMPACT_ABOVE_FAILING", compact_above)
    builtin, observers = _moving_cubes_frames(shutter=2, eyes=True)
    scene = mi.load_dict(builtin.build())
    runs = _both(scene, observers, builtin.animation(), spp=4, sampler="independent")
    _assert_same(observers, *runs)


def test_which_chunks_are_fused():
    materials = MaterialTable(_scene("cornell-glossy"))
    default = MultiviewSettings()
    assert fused.fits(default, materials, 2) and fused.fits(default, materials, 64)
    assert not fused.fits(default, materials, 65)
    assert not fused.fits(MultiviewSettings(fused_max_members=0), materials, 2)
    # The O(M^2) denominators of a selection roulette: fused for small rigs only.
    jacobian = MultiviewSettings(jacobian_selection=True)
    assert fused.fits(jacobian, materials, 9) and not fused.fits(jacobian, materials, 10)
    with pytest.raises(MvptError, match="fused_max_members"):
        MultiviewSettings.from_dict({"fused_max_members": -1})


def test_the_fused_kernel_does_not_grow_with_the_rig():
    """The member slots are loops (their values in local memory), not code
    unrolled per member: a chunk of 9 members is a kernel of the same size as
    one of 2, and a shift to one more member costs no code."""
    from mvpt.kernels import kernel_log

    def largest_kernel(rig: str) -> int:
        observers = _rig("cornell-glossy", rig, 16)
        # (share_sharp_lobes: without it stereo alone has the sharp-lobe test's code.)
        with kernel_log() as log:
            render_job(_scene("cornell-glossy"), list(observers), RenderSettings(
                method="multiview", seed=1, spp=1, freeze_kernels=False,
                multiview={"share_sharp_lobes": True},
            ))  # fmt: skip
        return max(e.get("operation_count", 0) for e in log.entries)

    stereo, grid = largest_kernel("stereo:0.065"), largest_kernel("grid:3x3:0.05")
    # (Unrolled, the 3 x 3 grid's kernel was about 2,500 operations larger.)
    assert abs(grid - stereo) <= 20, (stereo, grid)
