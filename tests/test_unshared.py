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
    assert (extra["u"], extra["cost_ratio_measured"]) == (2.0, None)  # sqrt(2 x 2)
    for off in (
        RenderSettings(method="independent", spp=16),
        RenderSettings(method="multiview", spp=16, multiview={"unshared_paths": False}),
        RenderSettings(method="multiview", spp=16, multiview={"unshared_alpha": 0.001}),
    ):
        _, stats = render_job(scene, observers, off.validate())
        assert "unshared_paths" not in stats


def test_wider_filters_take_extra_paths_by_whole_edge_groups():
    """With a gaussian the sharp sphere's pixels are still unshared (and
    compare's ``sharp`` class says so) and take extra paths; within the
    filter's reach of the film's edge, every group of the band
    (CameraArray.edge_groups) that holds an unshared pixel takes them whole,
    the others none; the pass's splats divide by the map."""
    from dataclasses import replace

    from mvpt.compare.metrics import pixel_classes
    from mvpt.film import Film
    from mvpt.integrators.unshared import UnsharedPaths, extra_pixels

    scene, observers = _setup()
    wide = [replace(o, pixel_filter="gaussian") for o in observers]
    cameras = CameraArray(wide)
    pixels = unshared_pixels(scene, cameras, MaterialTable(scene), 0.05)
    classes = pixel_classes(scene, wide)
    assert all(classes[o.name]["sharp"].any() for o in wide)
    groups = cameras.edge_groups()
    band = groups >= 0
    assert band.any() and not band.all()
    assert np.array_equal(extra_pixels(pixels, CameraArray(observers)), pixels)  # the box
    # One unshared pixel in the band: its group takes extra paths, all of it.
    one = np.flatnonzero(band)[len(np.flatnonzero(band)) // 2]
    marked = pixels.copy()
    marked[one] = True
    taken = extra_pixels(marked, cameras)
    assert np.array_equal(taken & ~band, pixels & ~band)
    assert taken[groups == groups[one]].all() and 1 < (groups == groups[one]).sum() < band.sum()
    for g in np.unique(groups[band]):  # each group all or none, by whether it holds one
        inside = groups == g
        held = marked[inside].any()
        assert taken[inside].all() == held and taken[inside].any() == held
    taken = extra_pixels(pixels, cameras)
    _, stats = render_job(scene, wide, RenderSettings(method="multiview", spp=16).validate())
    assert stats["unshared_paths"]["pixels"] == int(taken.sum())
    assert stats["unshared_paths"]["extra_paths_per_pixel"] == 16
    # The map of a pass: 1 + e / spp on the pixels that take them, 1 elsewhere.
    extra = UnsharedPaths(scene, cameras, taken, 0, 1 << 20)
    share = np.array(extra.plan(Film(cameras, sub_bins=False, weights=False), 16, False))
    assert np.array_equal(share, np.where(taken, 2.0, 1.0).astype(np.float32))


def test_extra_count_from_the_costs(monkeypatch):
    """u = sqrt(K c_mv / c_ind): the default cost ratio until c_ind is
    measured, and at least that ratio after (c_mv: the last pass's multi-view
    seconds per path); fixed before
    each pass; in time mode a pass of fewer than MIN_LAUNCH_LANES extra paths
    takes none, but the first (its launch compiles the kernel)."""
    from mvpt.film import Film
    from mvpt.integrators import unshared

    scene, observers = _setup(rig="grid:2x2:0.05", res=32)
    cameras = CameraArray(observers)
    film = Film(cameras, sub_bins=False, weights=False)
    pixels = unshared_pixels(scene, cameras, MaterialTable(scene), 0.05)
    extra = unshared.UnsharedPaths(scene, cameras, pixels, 0, 1 << 20)
    # K = 4, ratio 2: u = sqrt(8) = 2.83 -> 1.83 x 16 = 29.
    assert extra.extra_count(16, None) == extra.extra_count(16, 15e-6) == 29
    extra.path_seconds = 1e-6  # c_mv 15 us, c_ind 1 us: ratio 15
    assert extra.extra_count(16, 15e-6) == round((np.sqrt(4 * 15.0) - 1) * 16)
    extra.path_seconds = 1e-5  # ratio 1.5: the default's 2
    assert extra.extra_count(16, 15e-6) == 29
    # Time mode: the first pass's paths at once (not timed: it compiles), sized
    # with the default ratio; the next from the pass's measured c_mv.
    extra.path_seconds = None
    assert extra.plan(film, 16, True) is not None and extra.planned == 29
    extra.render_pass(16, 1.0)
    assert (extra.total.max(), extra.path_seconds) == (29, None)
    assert extra.mv_path_seconds == 1.0 / (16 * pixels.size)
    monkeypatch.setattr(unshared, "MIN_LAUNCH_LANES", 2 * 29 * int(pixels.sum()))
    assert np.all(np.array(extra.plan(film, 16, True)) == 1.0) and extra.planned == 0
    extra.render_pass(16, 1.0)  # nothing this pass
    assert extra.total.max() == 29 and extra.passes == 1
    assert extra.plan(film, 16, False) is not None  # spp mode: always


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
