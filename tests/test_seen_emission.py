"""The emission seen directly, estimated on its own (mvpt.integrators.seen_emission).

Its unbiasedness is checked with the estimators it joins (tests/test_multiview.py:
test_unbiased and test_seen_emission_with_the_independent_method, against a
reference whose paths estimate everything, and the broken density that must
fail).  Here: where its film points go, that its passes continue one
sequence, and where the renderer leaves the term to the paths.
"""

import numpy as np
from scenes import builtin_views

from mvpt.camera import CameraArray
from mvpt.integrators import render_job
from mvpt.integrators.seen_emission import SeenEmission, edge_pixels
from mvpt.job import RenderSettings


def _setup(rig="stereo:0.065", res=48):
    return builtin_views("cornell-box", rig, res)


def test_edge_pixels_hold_every_partly_lit_pixel():
    """A dense estimate of the emission seen: every pixel whose value lies
    strictly between 0 and the light's radiance (a light's edge crosses it)
    is an edge pixel, and the edge pixels are few."""
    scene, observers = _setup()
    cameras = CameraArray(observers)
    dense = SeenEmission(scene, cameras, 0.03, 0, 1 << 22)
    dense.weights[:] = 1.0  # 256 film points in every pixel
    dense.edge_count = lambda spp, path_seconds=None: 256
    dense.render_pass(1)
    red = np.concatenate([img[..., 0].ravel() for img in dense.images().values()])
    partly = (red > 1e-3) & (red < 18.387 - 1e-3)
    assert partly.sum() >= 20
    edge = edge_pixels(scene, cameras)
    assert edge[partly].all(), f"{(partly & ~edge).sum()} partly lit pixels missed"
    assert edge.mean() < 0.1


def test_passes_continue_one_sequence():
    """Five passes of n film points per edge pixel give the image that one
    pass of 5n gives (the same points of each pixel's sequence)."""
    scene, observers = _setup()
    cameras = CameraArray(observers)
    images = []
    for passes in (1, 5):
        seen = SeenEmission(scene, cameras, 0.03, 3, 1 << 22)
        seen.edge_count = lambda spp, path_seconds=None, p=passes: 320 // p
        for _ in range(passes):
            seen.render_pass(1)
        images.append(np.concatenate([v.ravel() for v in seen.images().values()]))
    edge = np.repeat(seen.edge, 3)
    np.testing.assert_allclose(images[0][edge], images[1][edge], rtol=1e-4, atol=1e-4)
    assert images[0][edge].max() > 1.0


def test_the_paths_estimate_it_where_it_is_off():
    """Off (seen_emission 0) and in adaptive renders the paths estimate the
    emission seen directly (no seen-emission stats); on, the light's inside
    is its radiance exactly in both methods (every film point sees it)."""
    scene, observers = _setup(res=64)
    for method in ("independent", "multiview"):
        on, stats_on = render_job(scene, observers, RenderSettings(method=method, spp=8).validate())
        assert stats_on["seen_emission"]["edge_pixels"] > 0
        off, stats_off = render_job(
            scene, observers, RenderSettings(method=method, spp=8, seen_emission=0.0).validate()
        )
        assert "seen_emission" not in stats_off
        adaptive = RenderSettings(method=method, spp=8, adaptive=True).validate()
        _, stats_adaptive = render_job(scene, observers, adaptive)
        assert "seen_emission" not in stats_adaptive
        for name in on:
            # Inside the light: its radiance plus what the light's white BSDF reflects.
            inside = on[name][..., 0] > 18.387
            assert inside.sum() >= 4
            assert np.abs(on[name][inside].mean() - off[name][inside].mean()) < 0.5


def test_films_skip_the_weight_sums_no_one_reads(monkeypatch):
    """With the emission seen directly on its own and no control variate, the
    path films keep no weight sums: the images are those of films that keep
    them, and the weight-sum summary says it has none."""
    import mvpt.film as film

    scene, observers = _setup(rig="grid:2x2:0.05", res=32)
    settings = RenderSettings(method="multiview", spp=8, seed=5).validate()
    lean, stats = render_job(scene, observers, settings)
    assert stats["control_variate"]["weight_sum_rms_deviation"] is None
    init = film.Film.__init__
    monkeypatch.setattr(
        film.Film,
        "__init__",
        lambda self, cams, sub_bins=True, weights=True: init(self, cams, sub_bins, True),
    )
    full, stats = render_job(scene, observers, settings)
    assert stats["control_variate"]["weight_sum_rms_deviation"] > 0
    for name in lean:
        np.testing.assert_allclose(lean[name], full[name], rtol=1e-5, atol=1e-6)


# -- small lights: smaller than a pixel, or a few pixels across ---------------

#: Side of each light in pixels: smaller than a pixel, one, three.
LIGHT_PIXELS = (0.3, 1.0, 3.0)
SMALL_RES, SMALL_FOV, SMALL_DISTANCE = 32, 40.0, 5.0


def _camera():
    """The camera of the small-lights and sky scenes: SMALL_DISTANCE in front of
    the origin, looking at it."""
    from mvpt.observers import Observer

    return Observer(
        name="cam", origin=(0, 0, SMALL_DISTANCE), target=(0, 0, 0), fov=SMALL_FOV,
        width=SMALL_RES, height=SMALL_RES,
    )  # fmt: skip


def _small_lights_scene():
    """A grey wall with a row of square lights facing the camera, each
    LIGHT_PIXELS[i] pixels across, off the pixel grid; a dim sky lights the wall."""
    import mitsuba as mi

    pixel = 2 * SMALL_DISTANCE * np.tan(np.radians(SMALL_FOV / 2)) / SMALL_RES
    scene = {
        "type": "scene",
        "sky": {"type": "constant", "radiance": {"type": "rgb", "value": 0.2}},
        "wall": {
            "type": "rectangle",
            "to_world": mi.ScalarTransform4f().translate([0, 0, -1]).scale([4, 4, 4]),
            "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.5}},
        },
    }
    for i, side in enumerate(LIGHT_PIXELS):
        x = (i - 1) * 0.8 + 0.37 * pixel
        scene[f"light{i}"] = {
            "type": "rectangle",
            "to_world": mi.ScalarTransform4f()
            .translate([x, 0.21 * pixel, 0])
            .scale([side * pixel / 2] * 3),
            "emitter": {"type": "area", "radiance": {"type": "rgb", "value": 50.0}},
        }
    return mi.load_dict(scene), [_camera()]


def _variance(scene, observers, seen_emission: float, runs: int = 12) -> float:
    """The sum over pixels of each pixel's variance over independent seeds."""
    images = []
    for seed in range(runs):
        s = RenderSettings(method="independent", spp=16, seed=seed, seen_emission=seen_emission)
        images.append(render_job(scene, observers, s)[0]["cam"])
    return float(np.var(np.stack(images), axis=0, ddof=1).sum())


def test_small_lights_are_edge_pixels():
    """Every pixel a small light covers is an edge pixel; the corner rays
    alone miss the light smaller than a pixel."""
    from mvpt.integrators import seen_emission

    scene, observers = _small_lights_scene()
    cameras = CameraArray(observers)
    dense = SeenEmission(scene, cameras, 0.03, 0, 1 << 22)
    dense.weights[:] = 1.0
    dense.edge_count = lambda spp, path_seconds=None: 1024
    dense.render_pass(1)
    lit = dense.images()["cam"][..., 0].ravel() > 0.2 + 1e-3  # above the sky-lit wall
    assert lit.sum() >= 3
    assert edge_pixels(scene, cameras)[lit].all()
    saved = seen_emission.SMALL_LIGHT_PIXELS
    try:
        seen_emission.SMALL_LIGHT_PIXELS = 0.0  # the corner rays only
        assert not edge_pixels(scene, cameras)[lit].all()
    finally:
        seen_emission.SMALL_LIGHT_PIXELS = saved


def test_small_lights_are_no_worse_than_the_paths():
    """With the default share the image's variance is at most the paths' own
    (seen_emission 0) within the noise of the variance estimate; the corner
    rays alone with one film point a pass outside their edges (the map
    before issue 21, the broken twin) give the small lights' pixels a film
    point a pass and are far worse."""
    from mvpt.integrators import seen_emission

    scene, observers = _small_lights_scene()
    runs = 12
    # A sum of per-pixel variances over `runs` seeds: relative standard error
    # at most sqrt(2 / (runs - 1)) (one dominant pixel); 3 sigma.
    limit = 1 + 3 * np.sqrt(2 / (runs - 1))
    paths = _variance(scene, observers, 0.0, runs)
    default = _variance(scene, observers, 0.03, runs)
    assert default <= limit * paths, f"variance {default:.3g} against the paths' {paths:.3g}"
    saved = seen_emission.SMALL_LIGHT_PIXELS
    try:
        seen_emission.SMALL_LIGHT_PIXELS = 0.0
        seen_emission.ONE_A_PASS_ELSEWHERE = True
        broken = _variance(scene, observers, 0.03, runs)
    finally:
        seen_emission.SMALL_LIGHT_PIXELS = saved
        seen_emission.ONE_A_PASS_ELSEWHERE = False
    assert broken > limit * paths, f"broken twin {broken:.3g} against the paths' {paths:.3g}"


# -- the sky seen directly past an object's border ------------------------------


def _sky_scene():
    """A dark square before a bright constant sky, its border across the view."""
    import mitsuba as mi

    scene = {
        "type": "scene",
        "sky": {"type": "constant", "radiance": {"type": "rgb", "value": 10.0}},
        "square": {
            "type": "rectangle",
            "to_world": mi.ScalarTransform4f().translate([-1.03, -0.41, 0]),
            "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.05}},
        },
    }
    return mi.load_dict(scene), [_camera()]


def test_the_sky_past_a_border_is_an_edge(monkeypatch):
    """The environment seen directly counts in the edge map: the pixels its
    border with the square crosses are edge pixels, and they get more film
    points and less variance than the map without the sky gave them (the
    broken twin: rays that leave the scene seeing no emission)."""
    from mvpt.integrators import seen_emission

    scene, observers = _sky_scene()
    cameras = CameraArray(observers)
    dense = SeenEmission(scene, cameras, 0.03, 0, 1 << 22)
    dense.weights[:] = 1.0
    dense.edge_count = lambda spp, path_seconds=None: 1024
    dense.render_pass(1)
    red = dense.images()["cam"][..., 0].ravel()
    partly = (red > 0.1) & (red < 10.0 - 0.1)  # the sky and the square share the pixel
    assert partly.sum() >= 20
    edge = edge_pixels(scene, cameras)
    assert edge[partly].all() and edge.mean() < 0.25
    # A share that gives the edge pixels extra points in spp mode (0.03 x 16
    # spp x 1024 pixels over about 150 edge pixels is fewer than 16).
    runs = 12
    limit = 1 + 3 * np.sqrt(2 / (runs - 1))
    fixed = _variance(scene, observers, 0.5, runs)
    monkeypatch.setattr(seen_emission, "BROKEN_NO_SKY", True)
    assert not edge_pixels(scene, cameras).any()
    broken = _variance(scene, observers, 0.5, runs)
    assert broken > limit * fixed, f"without the sky {broken:.3g}, with it {fixed:.3g}"


def _image_sums(scene, observers, seen_emission: float, runs: int = 12) -> np.ndarray:
    """Each seed's sum over the image's pixels (red), at 64 spp."""
    sums = []
    for seed in range(runs):
        s = RenderSettings(method="independent", spp=64, seed=seed, seen_emission=seen_emission)
        sums.append(render_job(scene, observers, s)[0]["cam"][..., 0].sum())
    return np.array(sums)


def test_a_light_the_corner_rays_miss_is_the_paths(monkeypatch):
    """With the corner rays alone (no small-light boxes), the light smaller
    than a pixel slips between them and its pixel is left to the paths
    (RenderContext.emission_map): the image's sum matches the paths' own
    (seen_emission 0) within 4 sigma of the seeds' spread; with the paths
    adding the emission seen directly nowhere (the broken twin) the light is
    lost."""
    from mvpt.integrators import seen_emission

    scene, observers = _small_lights_scene()
    monkeypatch.setattr(seen_emission, "SMALL_LIGHT_PIXELS", 0.0)
    paths = _image_sums(scene, observers, 0.0)

    def z(sums):
        se = np.sqrt(sums.var(ddof=1) / sums.size + paths.var(ddof=1) / paths.size)
        return abs(sums.mean() - paths.mean()) / se

    assert z(_image_sums(scene, observers, 0.03)) < 4.0
    monkeypatch.setattr(seen_emission, "BROKEN_PATHS_MAP", True)
    assert z(_image_sums(scene, observers, 0.03)) > 4.0
