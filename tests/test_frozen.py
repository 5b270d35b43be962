"""Frozen chunk launches (mvpt.integrators.frozen) render what traced ones render.

Each case renders a job with ``freeze_kernels`` off and on and asks for the
same images (one Dr.Jit thread: the same order of the film's atomic
additions, so the same bits; a few ulps allowed) and the same counters.  The
passes and chunks are of several widths (spp not a multiple of the pass
size, a wavefront that leaves a short last chunk), so replays run at widths
other than their recording's.  Two renderers with different settings in one
process, launched in turn, must each replay their own recordings.
"""

from dataclasses import replace

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest
from scenes import builtin_views

from mvpt.integrators import render_job
from mvpt.integrators.renderer import Renderer
from mvpt.job import RenderSettings
from mvpt.scene.builtin import get_builtin

#: The counters that must not change (stats.json).
COUNTERS = ("paths", "camera_rays", "contributions", "visible", "kept_by_roulette")


def _render(scene, observers, settings, **kw):
    images, stats = render_job(scene, observers, settings, **kw)
    return np.stack([images[o.name] for o in observers]), stats


def _same(scene, observers, settings, **kw):
    """Plain and frozen renders: the same images and counters; the frozen stats."""
    dr.set_thread_count(1)
    plain, ps = _render(scene, observers, replace(settings, freeze_kernels=False), **kw)
    frozen, fs = _render(scene, observers, replace(settings, freeze_kernels=True), **kw)
    np.testing.assert_allclose(frozen, plain, rtol=1e-5, atol=1e-7)
    assert np.abs(plain).max() > 0
    for key in COUNTERS:
        assert fs.get(key) == ps.get(key), key
    assert fs["nonfinite_samples"] == ps["nonfinite_samples"] == 0
    return fs


# wavefront_size 1024 on 15 x 13 films: chunks of several widths, a short last one.
SMALL = dict(spp=10, pass_spp=4, wavefront_size=1024, seed=3, quiet=True)


@pytest.mark.parametrize(
    "scene_name, rig, method, options",
    [
        ("cornell-box", "stereo:0.065", "independent", {}),
        ("cornell-glossy", "grid:2x2:0.05", "multiview", {}),  # fused, unshared paths
        ("cornell-box", "stereo:0.065", "multiview", {"jacobian_selection": True}),
        # Passes of 9 and 4 spp: the stratified sampler bakes each count into the code.
        ("cornell-box", "stereo:0.065", "stratified", {}),
    ],
)
def test_frozen_renders_the_same_images(scene_name, rig, method, options):
    scene, observers = builtin_views(scene_name, rig, 16)
    observers = [replace(o, width=15, height=13) for o in observers]
    small = SMALL
    if method == "stratified":
        method, small = "multiview", {**SMALL, "sampler": method, "spp": 22, "pass_spp": 9}
    settings = RenderSettings(method=method, multiview=options, **small).validate()
    stats = _same(scene, observers, settings)
    frozen = stats["frozen"]
    # Replays happened: each recording launched twice or more on average.
    assert frozen["launches"] >= 2 * frozen["recordings"], frozen


def test_frozen_adaptive_and_motion_renders_are_the_same():
    """Adaptive passes (a density map per pass) are frozen; motion passes are
    traced (their step's time and open set are in the code): both unchanged."""
    scene, observers = builtin_views("cornell-box", "stereo:0.065", 12)
    settings = RenderSettings(
        method="multiview", adaptive=True, spp=32, pass_spp=4, seed=1, quiet=True
    )
    stats = _same(scene, observers, settings.validate())
    assert stats["frozen"]["launches"] > stats["frozen"]["recordings"]
    builtin = get_builtin("cornell-moving-cubes")
    scene = mi.load_dict(builtin.build())
    from mvpt.observers import parse_rig

    frames = parse_rig("frames:3:3:2", replace(builtin.camera, width=12, height=12))
    settings = RenderSettings(method="multiview", spp=4, sampler="independent", quiet=True)
    stats = _same(scene, frames, settings.validate(), animation=builtin.animation())
    assert stats["frozen"]["launches"] == 0


def test_two_renderers_in_turn_replay_their_own_recordings():
    """Renderers of one scene with other settings (depth, chunk size) launched
    pass by pass in turn: each one's images are its plain render's."""
    dr.set_thread_count(1)
    scene, observers = builtin_views("cornell-box", "stereo:0.065", 12)
    variants = [
        RenderSettings(method="multiview", max_depth=2, **SMALL),
        RenderSettings(method="multiview", max_depth=5, **{**SMALL, "wavefront_size": 4096}),
    ]
    images = {}
    for freeze in (False, True):
        renderers = [
            Renderer(scene, observers, replace(s, freeze_kernels=freeze), None, False, False)
            for s in variants
        ]
        runs = [r.passes() for r in renderers]
        for _ in range(3):
            for run in runs:
                next(run, None)
        for i, r in enumerate(renderers):
            result, _ = r.finish()
            images[freeze, i] = np.stack([result[o.name] for o in observers])
    for i in range(len(variants)):
        np.testing.assert_allclose(images[True, i], images[False, i], rtol=1e-5, atol=1e-7)
    assert not np.allclose(images[False, 0], images[False, 1])  # the settings do differ
