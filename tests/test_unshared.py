"""The extra paths of the pixels the multi-view method cannot share
(mvpt.integrators.unshared).

Their unbiasedness is checked with the estimator they join
(tests/test_multiview.py: test_unbiased on cornell-glossy, whose copper
sphere, alpha 0.01, is unshared, and on the suite's tire, whose textured
principled tire is unshared in about 30% of the pixels; and the broken count
that must fail).
Here: which pixels get them, how many, and where the renderer leaves them out.
"""

import drjit as dr
import mitsuba as mi
import numpy as np
from scenes import builtin_views

from mvpt.camera import CameraArray
from mvpt.integrators import render_job
from mvpt.integrators.unshared import unshared_pixels
from mvpt.job import RenderSettings
from mvpt.sharing.materials import GLOSSY, MaterialTable


def _setup(rig="stereo:0.065", res=48):
    return builtin_views("cornell-glossy", rig, res)


def test_unshared_pixels_hold_the_sharp_surfaces():
    """Every pixel whose centre sees the alpha = 0.01 sphere is unshared; the
    floor (alpha 0.1) and the walls are not, so the unshared pixels are few;
    with a limit below every alpha there are none."""
    scene, observers = _setup()
    cameras = CameraArray(observers)
    materials = MaterialTable(scene)
    pixel = dr.arange(mi.UInt32, cameras.pixel_total)
    k, x, y = cameras.pixel_of(pixel)
    centre = mi.Point2f(mi.Float(x) + 0.5, mi.Float(y) + 0.5)
    si = scene.ray_intersect(cameras.sample_ray(k, centre, mi.Point2f(0.5), 0.0))
    mode, alpha = materials.lookup(si, True)
    sphere = np.array(si.is_valid() & (mode >= GLOSSY) & (alpha < 0.02), dtype=bool)
    assert sphere.sum() >= 20
    unshared = unshared_pixels(scene, cameras, materials, 0.05)
    assert unshared[sphere].all()
    assert unshared.mean() < 0.1
    assert not unshared_pixels(scene, cameras, materials, 0.005).any()


def test_a_dense_rig_shares_the_sharp_lobe():
    """Views 0.01 apart at about 4 units see the alpha = 0.01 sphere within
    0.0025 rad of each other, inside its lobe: it is shared there, and only
    the delta surfaces (none in this scene) would be unshared; 0.065 apart
    (stereo, 0.016 rad) it is not."""
    scene, observers = builtin_views("cornell-glossy", "grid:2x2:0.01", 48)
    cameras = CameraArray(observers)
    assert not unshared_pixels(scene, cameras, MaterialTable(scene), 0.05).any()
    scene, observers = _setup()
    assert unshared_pixels(scene, CameraArray(observers), MaterialTable(scene), 0.05).any()


def test_extra_paths_where_the_method_cannot_share():
    """spp mode: (sqrt(2 K) - 1) spp extra paths per unshared pixel (K = 2
    views: 1 x 16); none for the independent method, with the switch
    off, or where no pixel is unshared."""
    scene, observers = _setup()
    settings = RenderSettings(method="multiview", spp=16).validate()
    _, stats = render_job(scene, observers, settings)
    extra = stats["unshared_paths"]
    assert extra["pixels"] > 0
    assert extra["extra_paths_per_pixel"] == 16
    assert extra["paths"] == 16 * extra["pixels"]
    for off in (
        RenderSettings(method="independent", spp=16),
        RenderSettings(method="multiview", spp=16, multiview={"unshared_paths": False}),
        RenderSettings(method="multiview", spp=16, multiview={"unshared_alpha": 0.001}),
    ):
        _, stats = render_job(scene, observers, off.validate())
        assert "unshared_paths" not in stats


def test_extra_count_from_the_costs(monkeypatch):
    """u = sqrt(K c_mv / c_ind): the default cost ratio until c_ind is
    measured; small or first passes leave the estimate alone; in time mode the
    paths wait for a launch of MIN_LAUNCH_LANES."""
    from mvpt.integrators import unshared

    scene, observers = _setup(rig="grid:2x2:0.05", res=32)
    cameras = CameraArray(observers)
    pixels = unshared_pixels(scene, cameras, MaterialTable(scene), 0.05)
    extra = unshared.UnsharedPaths(scene, cameras, pixels, 0, 1 << 20)
    # K = 4, ratio 2: u = sqrt(8) = 2.83 -> 1.83 x 16 = 29.
    assert extra.extra_count(16, None) == extra.extra_count(16, 1.0) == 29
    extra.path_seconds = 1e-6  # c_mv = 1 s / (16 x 4096 pixels) = 15.3 us: ratio 15.3
    assert extra.extra_count(16, 1.0) == round((np.sqrt(4 * 1.0 / (16 * 4096) / 1e-6) - 1) * 16)
    # Time mode: the first launch at once (not timed: it compiles), then the paths
    # are owed until a launch has MIN_LAUNCH_LANES of them.
    extra.path_seconds = None
    n = extra.extra_count(16, 1.0)
    extra.render_pass(16, 1.0)
    assert (extra.owed, extra.total.max(), extra.path_seconds) == (0, n, None)
    monkeypatch.setattr(unshared, "MIN_LAUNCH_LANES", 2 * n * int(pixels.sum()))
    extra.render_pass(16, 1.0)
    assert (extra.owed, extra.total.max()) == (n, n)
    extra.render_pass(16, 1.0)  # a small launch: not timed either
    assert extra.owed == 0 and extra.path_seconds is None
    assert extra.total[pixels].min() == extra.total.max() == 3 * n
