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
from test_sobol import _t_value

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


def test_the_estimator_leaves_out_the_sharpest_lobes():
    """The paths that hit the copper sphere (alpha 0.01) are not shared where
    the views are 0.05 rad apart (stereo 0.2 at about 4 units; unless
    share_sharp_lobes); 0.016 rad apart (stereo 0.065) its lobes overlap and it
    is shared, though its pixels get the extra paths; 0.0025 rad apart
    neither; on a rig of four views it is shared however far apart."""
    for rig, fewer, extra in (
        ("stereo:0.2", True, True),
        ("stereo:0.065", False, True),
        ("grid:2x2:0.01", False, False),
        ("grid:2x2:0.2", False, True),  # four views: shared (SHARP_MAX_VIEWS)
    ):
        scene, observers = builtin_views("cornell-glossy", rig, 32)
        shareable, stats = [], None
        for sharp in (False, True):
            settings = RenderSettings(
                method="multiview", spp=4, multiview={"share_sharp_lobes": sharp}
            )
            stats = render_job(scene, observers, settings.validate())[1]
            shareable.append(stats["shareable_paths"])
        paths = 4 * 32 * 32 * len(observers)
        if fewer:  # the sphere: a few per cent of the paths
            assert 0.005 * paths < shareable[1] - shareable[0] < 0.1 * paths, rig
        else:
            assert shareable[0] == shareable[1], rig
        assert ("unshared_paths" in stats) == extra, rig


def test_spread_is_a_lower_bound_of_every_views_angle():
    """CameraArray.spread_at(p) <= s / |p - o_k| for every camera k (s: the
    smallest spacing of the rig), at points near and far, inside the rig too;
    close to it far from the rig."""
    _, observers = builtin_views("cornell-glossy", "grid:3x3:0.3", 8)
    cameras = CameraArray(observers)
    origins = np.array([o.origin for o in observers])
    d = np.linalg.norm(origins[:, None] - origins[None], axis=-1)
    s = d[d > 0].min()
    rng = np.random.default_rng(1)
    points = origins.mean(0) + rng.normal(size=(500, 3)) * rng.choice([0.1, 1, 10], (500, 1))
    spread = np.array(cameras.spread_at(mi.Point3f(*(points.T.astype(np.float32)))))
    nearest = np.linalg.norm(points[:, None] - origins[None], axis=-1).min(axis=1)
    assert np.all(spread <= s / nearest * (1 + 1e-5))
    # Close to the bound where the rig is small seen from p (as from a scene's points).
    radius = np.linalg.norm(origins - origins.mean(0), axis=1).max()
    far = np.linalg.norm(points - origins.mean(0), axis=1) > 10 * radius
    assert far.sum() > 50 and np.all(spread[far] >= 0.8 * s / nearest[far])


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


def test_wider_filters_take_more_native_samples():
    """With a gaussian the sharp sphere's pixels are still unshared (and
    compare's ``sharp`` class says so), but get no extra paths (box views
    only): m = round(sqrt(2 K)) = 2 spp of the pass's own native samples
    instead, but within the filter's reach of the film's edge; none for the
    independent method or with the switch off."""
    from dataclasses import replace

    from mvpt.compare.metrics import pixel_classes
    from mvpt.integrators.unshared import native_counts

    scene, observers = _setup()
    wide = [replace(o, pixel_filter="gaussian") for o in observers]
    cameras = CameraArray(wide)
    pixels = unshared_pixels(scene, cameras, MaterialTable(scene), 0.05)
    classes = pixel_classes(scene, wide)
    assert all(classes[o.name]["sharp"].any() for o in wide)
    counts = native_counts(pixels, cameras)
    band = np.zeros(pixels.size, dtype=bool)
    band[np.concatenate(cameras.edge_band())] = True
    assert set(np.unique(counts)) == {1, 2}
    assert np.array_equal(counts == 2, pixels & ~band)
    assert native_counts(pixels, CameraArray(observers)) is None  # box views: extra paths
    settings = RenderSettings(method="multiview", spp=4).validate()
    _, stats = render_job(scene, wide, settings)
    assert "unshared_paths" not in stats
    more = stats["unshared_native_samples"]
    assert more == {"pixels": int((counts == 2).sum()), "samples_per_spp": 2}
    spp = np.mean(list(stats["spp"].values()))
    assert spp == 4 * (1 + more["pixels"] / pixels.size)
    for off in (
        replace(settings, method="independent"),
        RenderSettings(method="multiview", spp=4, multiview={"unshared_paths": False}),
    ):
        _, stats = render_job(scene, wide, off.validate())
        assert "unshared_native_samples" not in stats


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


def test_extra_paths_light_samples_are_stratified_across_launches():
    """With vertex strata, a pixel's extra paths of two launches (4 + 4, as
    time mode launches them pass by pass) continue one sequence: their 8 light
    samples are a (0, 3, 2)-net, one in each of the 8 cells of every 2^a x 2^b
    grid (a + b = 3).  Without, they are the sampler's random points."""
    from mvpt.integrators.wavefront import counted_samples, make_sampler

    _, observers = _setup(res=8)
    cameras = CameraArray(observers)
    n = cameras.pixel_total
    sampler = make_sampler("independent", 1)

    def light_points(vertex_strata):
        points, first = [], np.zeros(n, dtype=np.uint32)
        for launch in range(2):
            counts = np.full(n, 4, dtype=np.uint32)
            for s in counted_samples(
                cameras, sampler, counts, first, 7, 3, launch, 11, 1 << 20, vertex_strata
            ):
                v = s.vertex()
                u = v.light if v is not None else sampler.next_2d()
                points.append(np.stack([np.array(s.pixel), np.array(u.x), np.array(u.y)], 1))
            first += counts
        return np.concatenate(points)

    def nets(points):
        """The share of pixels whose 8 light samples are a (0, 3, 2)-net."""
        ok = []
        for q in range(n):
            u = points[points[:, 0] == q][:, 1:]
            assert len(u) == 8
            ok.append(_t_value((u * 2**24).astype(np.uint64) << np.uint64(8)) == 0)
        return np.mean(ok)

    assert nets(light_points(True)) == 1.0
    assert nets(light_points(False)) < 0.2
