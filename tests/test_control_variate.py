"""The weight-sum control variate (mvpt.film.combine_halves).

Each pixel's sum of sample weights C (the estimator applied to radiance 1) has
expectation exactly one sample per pixel when the estimator is unbiased: the
MIS weights of all techniques sum to one and the filter integrates to one.
The control variate subtracts the other half's pixel estimate times C / n - 1.

Checked here: the weight sums really are unbiased for 1 (per view and per 4x4
block, from independent runs), and the same check fails for the biased
approximate weights; the corrected image has far less noise where the radiance
is constant (the directly seen light); spp mode renders exactly the asked spp
in the passes the control variate needs.  That the corrected image is unbiased
is test_multiview.py's job (its multi-view renders run with it on).
"""

from dataclasses import replace

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest
from mcstats import weight_sum_check, zscores
from test_multiview import TIRE, TIRE_RES, TIRE_RIG
from test_multiview import _rig as _scene_rig
from test_multiview import _scene as _any_scene

from mvpt.film import combine_halves
from mvpt.integrators import Renderer, render_job
from mvpt.job import RenderSettings
from mvpt.observers import Observer, parse_rig
from mvpt.scene.builtin import get_builtin

RUNS = 8


def _scene(name: str = "cornell-box"):
    # (test_multiview's cache: one scene alive, tests/scenes.py)
    return _any_scene(name)


def _rig(rig: str, res: int, pixel_filter: str = "box"):
    """The rig at res x res; ``pixel_filter`` "NAME-cut": without sample_border."""
    camera = get_builtin("cornell-box").camera
    name, _, cut = pixel_filter.partition("-")
    return [
        replace(o, width=res, height=res, pixel_filter=name, sample_border=not cut)
        for o in parse_rig(rig, camera)
    ]


def _renders(observers, method, spp, scene=None, **settings):
    """RUNS renders of ``scene`` (default: the cornell box): (images (R, K, H,
    W, 3), weight sums (R, K, H, W, 1)).

    The paths estimate the emission seen directly here (seen_emission 0, unless
    asked): what the control variates correct is in their images then."""
    settings.setdefault("seen_emission", 0.0)
    scene = _scene() if scene is None else scene
    images, sums = [], []
    for r in range(RUNS):
        s = RenderSettings(method=method, spp=spp, seed=r, sampler="multijitter", **settings)
        img, stats = render_job(scene, observers, s)
        images.append([img[o.name] for o in observers])
        sums.append([stats["_weight_sums"][o.name][..., None] for o in observers])
    return np.array(images), np.array(sums)


@pytest.mark.parametrize(
    ("method", "pixel_filter", "scene"),
    [
        ("multiview", "box", "cornell-box"),
        ("multiview", "tent", "cornell-box"),
        ("independent", "tent", "cornell-box"),
        pytest.param("multiview", "box", TIRE, id="multiview-box-tire-small"),
    ],
)
def test_weight_sums_are_one_in_expectation(method, pixel_filter, scene):
    """Per-pixel film patterns: with the default one per view, every block's
    sums move with that render's pattern, and the chi-square over blocks
    (which counts them as independent) spreads wider than its limit allows.

    Also on the suite's tire (tests/scenes/tire-small, TIRE_RES): textured
    principled lobes in the denominators.  The image tests there run with
    the control variate, which undoes weights all off by one factor; this
    check is the one that sees them."""
    if scene == TIRE:
        rig = _scene_rig(TIRE, TIRE_RIG, TIRE_RES)
        observers = [replace(o, pixel_filter=pixel_filter) for o in rig]
    else:
        observers = _rig("grid:3x3:0.05", 32, pixel_filter)
    _, sums = _renders(
        observers,
        method,
        16,
        _any_scene(scene),
        film_strata="per-pixel",
        multiview={"jacobian_selection": True},
    )
    assert sums.std() > 1e-3, "the weight sums do vary: the check has something to check"
    z_view, chi2, limit = weight_sum_check(sums)
    assert z_view < 4.5, f"a view's mean weight sum is off by {z_view:.1f} sigma"
    assert chi2 < limit, f"4x4 blocks: chi2/dof {chi2:.2f} >= {limit:.2f}"


@pytest.mark.slow
def test_weight_sums_with_the_gaussian_filter():
    """Mitsuba's gaussian without sample_border (an XML film's default): shifted
    film points reach 1.5 pixels beyond the film's edge, where the native
    film points of the border pixels do too; their pixels' filters are cut at
    the edge and renormalised.  (Leaving the views whose projection lands
    there out of the multi-view weights fails it: z 8.3, chi2/dof 5.4.)"""
    rig = _rig("grid:3x3:0.05", 24, "gaussian-cut")
    # Two stddevs (read per lane): the weights take each view's own cover.
    rig = [replace(o, filter_stddev=0.4) if i % 2 else o for i, o in enumerate(rig)]
    _, sums = _renders(rig, "multiview", 16)
    assert sums.std() > 1e-3, "the weight sums do vary: the check has something to check"
    z_view, chi2, limit = weight_sum_check(sums)
    assert z_view < 4.5, f"a view's mean weight sum is off by {z_view:.1f} sigma"
    assert chi2 < limit, f"4x4 blocks: chi2/dof {chi2:.2f} >= {limit:.2f}"


@pytest.mark.parametrize("weights", ["paper", "selected"])
def test_biased_weights_fail_the_weight_sum_check(weights):
    """The approximate weights do not sum to one over the techniques."""
    observers = _rig("grid:3x3:0.05", 32)
    _, sums = _renders(
        observers, "multiview", 16, multiview={"weights": weights, "jacobian_selection": True}
    )
    z_view, chi2, limit = weight_sum_check(sums)
    assert chi2 > limit or z_view > 4.5, f"{weights}: chi2 {chi2:.2f}, z {z_view:.1f} passed"


def test_independent_box_weights_are_exact():
    """Box filter, static scene: every pixel gets exactly n samples of weight 1.
    (At 64x64 this once caught a sample at 24 + 0.99999994, which float32
    rounds to 25: it landed in the neighbouring pixel.)  The emission seen
    directly by the paths: the films then keep their weight sums."""
    observers = _rig("grid:3x3:0.05", 64)
    settings = RenderSettings(
        method="independent", spp=16, sampler="multijitter", seen_emission=0.0
    )
    _, stats = render_job(_scene(), observers, settings)
    for o in observers:
        np.testing.assert_allclose(stats["_weight_sums"][o.name], 1.0, rtol=1e-6)


def test_control_variate_removes_the_count_noise_on_the_light():
    """Inside the directly seen light the radiance is constant: the native
    estimate is exact there, and what noise the multi-view image has comes from
    how many shared samples land in each pixel.  The control variate removes it
    (measured: 136x less variance at 64x64 and 8 spp).  With one film pattern
    per pixel (film_strata "per-pixel") the walls have count noise as well and
    it helps over the whole image (1.6x); with the default pattern shared by a
    view's pixels, the samples shifted into a pixel are a whole copy of the
    other view's pattern, little count noise is left outside the light, and
    over the whole image at 8 spp the other half's noisy radiance at the
    light's border costs about as much as the control variate saves (there,
    1.3x more variance).  Off, the render is one pass whose film points follow
    one sequence, which covers the light's border better than two halves:
    that is why static renders leave it off by default (Schedule.film_sequence)."""
    observers = _rig("grid:3x3:0.05", 64)
    for strata in ("shared", "per-pixel"):
        on, _ = _renders(observers, "multiview", 8, control_variate=True, film_strata=strata)
        off, _ = _renders(
            observers,
            "multiview",
            8,
            control_variate=False,
            emitter_control_variate=False,
            film_strata=strata,
        )
        mean = 0.5 * (on.mean(axis=0) + off.mean(axis=0)).mean(axis=-1)  # (K, H, W)
        # The light's inside: bright pixels whose 8 neighbours are bright too.
        bright = mean > 3.0
        inner = bright.copy()
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                inner &= np.roll(np.roll(bright, dy, axis=1), dx, axis=2)
        assert inner.sum() >= 20, "the light must cover some pixels"
        var_on = on.var(axis=0, ddof=1).mean(axis=-1)
        var_off = off.var(axis=0, ddof=1).mean(axis=-1)
        assert var_off[inner].mean() > 100 * var_on[inner].mean(), strata
        if strata == "per-pixel":
            assert var_off.mean() > 1.2 * var_on.mean()


@pytest.mark.parametrize(
    ("method", "spp", "pixel_filter", "plan"),
    [
        ("multiview", 16, "box", [8, 8]),
        ("multiview", 10, "box", [4, 4, 2]),
        ("multiview", 6, "box", [2, 2, 2]),
        ("multiview", 64, "box", [30, 30, 4]),  # multijitter stratifies 30, not 32
        ("multiview", 1, "box", None),
        ("independent", 16, "box", None),
        ("independent", 8, "tent", [4, 4]),
    ],
)
@pytest.mark.parametrize("sampler", ["multijitter", "independent"])
def test_spp_mode_pass_plan(method, spp, pixel_filter, plan, sampler):
    """With the control variate on: two halves (as large as the sampler
    stratifies exactly); off, and by default for a static scene: one pass
    (its film points on one sequence)."""
    if sampler == "independent" and plan is not None:
        plan = [spp // 2, spp // 2] + ([1] if spp % 2 else [])
    observers = _rig("stereo:0.065", 8, pixel_filter)
    settings = RenderSettings(
        method=method, spp=spp, control_variate=True, sampler=sampler
    ).validate()
    renderer = Renderer(_scene(), observers, settings, None, False, False)
    assert renderer.schedule.plan == plan
    assert renderer.schedule.independent_halves == (
        plan is not None or spp == 1 and method == "multiview"
    )
    for cv in (False, None):
        off = RenderSettings(method=method, spp=spp, control_variate=cv).validate()
        renderer = Renderer(_scene(), observers, off, None, False, False)
        assert renderer.schedule.plan is None and not renderer.schedule.independent_halves


def test_spp_mode_renders_exactly_the_spp_asked():
    observers = _rig("stereo:0.065", 8)
    settings = RenderSettings(
        method="multiview", spp=10, sampler="multijitter", control_variate=True
    )
    _, stats = render_job(_scene(), observers, settings)
    assert stats["passes"] == 3 and stats["control_variate"]["applied"]
    assert stats["spp"] == {o.name: 10.0 for o in observers}


def _light_edge():
    """An emitting, non-reflecting wall of radiance 1 that ends at x = 0.013 in
    front of nothing: a vertical light border through the middle of the view."""
    to_world = mi.ScalarTransform4f().translate([-1.5 + 0.013, 0, 0]).scale([1.5, 3.0, 1.0])
    return mi.load_dict(
        {
            "type": "scene",
            "wall": {
                "type": "rectangle",
                "to_world": to_world,
                "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0, 0, 0]}},
                "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [1, 1, 1]}},
            },
        }
    )


def test_beta_from_the_other_half_is_what_keeps_it_unbiased():
    """The corrected image minus the plain one has mean exactly 0 (E[c] = 0, beta
    independent).  Taking beta from the same half turns the correction into
    the ratio estimator sum_i e_i S_i / C_i, which is biased at a light's
    border (docs/derivations.md): the same check catches that variant."""
    base = Observer("cam", (0.0, 0.0, 2.0), (0.0, 0.0, 0.0), fov=40, width=16, height=16)
    observers = parse_rig("grid:3x3:0.05", base)
    scene = _light_edge()
    right, same_half = [], []
    for r in range(4 * RUNS):
        settings = RenderSettings(
            method="multiview",
            spp=2,
            seed=r,
            sampler="independent",
            control_variate=True,
            seen_emission=0.0,  # the light's edge in the paths' images: the ratio bias
        )
        renderer = Renderer(scene, observers, settings.validate(), None, False, False)
        renderer.run(False)
        a, b = renderer.halves

        def image(x, y, cv):
            return np.stack(list(combine_halves(x, y, cv)[0].values()))

        # Per image column (the border runs down the middle), mean over views and rows.
        right.append((image(a, b, True) - image(a, b, False)).mean(axis=(0, 1, 3)))
        same_half.append((image(a, a, True) - image(a, a, False)).mean(axis=(0, 1, 3)))
    # Floored standard errors: with the film pattern shared by a view's pixels the
    # shifted samples fill most pixels' bins exactly, and the correction there is
    # 0 up to float32 rounding (it varies by about 1e-9 between runs).
    z_right = zscores(np.array(right), np.zeros(16), floor=1e-5)
    z_same = zscores(np.array(same_half), np.zeros(16), floor=1e-5)
    assert np.abs(z_right).max() < 4.5, (
        f"corrected - plain: off by {np.abs(z_right).max():.1f} sigma"
    )
    assert np.abs(z_same).max() > 4.5, f"same-half beta passed ({np.abs(z_same).max():.1f} sigma)"


def test_emitter_bins_are_the_bins_wholly_inside_a_light():
    """beta = Le in the bins whose four corners see the light, 0 in the ones the
    light's edge crosses and outside: on the half-lit wall, per pixel column."""
    from mvpt.camera import CameraArray
    from mvpt.integrators.emitter_cv import emitter_bins

    base = Observer("cam", (0.0, 0.0, 2.0), (0.0, 0.0, 0.0), fov=40, width=16, height=16)
    cameras = CameraArray([base])
    rows, beta = emitter_bins(_light_edge(), cameras, 4)
    full = np.zeros((16 * 16, 4, 3), np.float32)
    full[rows] = beta
    lit = full.reshape(16, 16, 2, 2, 3)[..., 0]  # (y, x, by, bx)
    # The wall covers world x < 0.013, about one half of the view, top to bottom.
    cols = lit.transpose(0, 2, 1, 3).reshape(32, 32)  # (bin row, bin column)
    assert np.all((cols == 0) | (cols == 1)), "beta is the wall's radiance or 0"
    assert np.all(cols == cols[:1]), "every bin row alike: the edge is vertical"
    lit_cols = cols[0] == 1
    assert 12 <= lit_cols.sum() <= 16, f"about half the bin columns lit, got {lit_cols.sum()}"
    # One contiguous run of lit bin columns, none straddling the edge.
    assert np.count_nonzero(np.diff(lit_cols.astype(int))) == 1


def test_emitter_control_variate_is_unbiased_and_a_data_dependent_beta_is_not():
    """The correction -sum_i beta_i (C_i / n - e_i) has mean 0 per image column
    on the half-lit wall (beta fixed before the render).  The same beta applied
    only where the render's own weight sum fell short (a gate that looks at the
    data) is biased: the check catches it."""
    base = Observer("cam", (0.0, 0.0, 2.0), (0.0, 0.0, 0.0), fov=40, width=16, height=16)
    observers = parse_rig("grid:3x3:0.05", base)
    scene = _light_edge()
    right, gated = [], []
    for r in range(4 * RUNS):
        settings = RenderSettings(
            method="multiview", spp=2, seed=r, sampler="independent", seen_emission=0.0
        )
        renderer = Renderer(scene, observers, settings.validate(), None, False, False)
        renderer.run(False)
        a, b = renderer.halves
        rows, beta = renderer.fixed_beta()  # the renderer's own: one bin per pixel here
        assert beta.shape[1] == a.bins
        n = a.spp + b.spp
        c = (a._host_weights() + b._host_weights()) / n - a.bin_shares()
        fixed = np.zeros((a.pixel_total, 3), np.float32)
        fixed[rows] = -np.einsum("pic,pi->pc", beta, c[rows])
        short = np.where(c[rows] < 0, c[rows], 0.0)
        wrong = np.zeros_like(fixed)
        wrong[rows] = -np.einsum("pic,pi->pc", beta, short)
        # Mean over views and rows, per column (the light's edge runs down the middle).
        for out, corr in ((right, fixed), (gated, wrong)):
            per_view = np.stack(list(a.cameras.split_pixels(corr).values()))
            out.append(per_view.mean(axis=(0, 1, 3)))
    z_right = zscores(np.array(right), np.zeros(16), floor=1e-6)
    z_gated = zscores(np.array(gated), np.zeros(16), floor=1e-6)
    assert np.abs(z_right).max() < 4.5, f"fixed beta: off by {np.abs(z_right).max():.1f} sigma"
    assert np.abs(z_gated).max() > 4.5, f"gated beta passed ({np.abs(z_gated).max():.1f} sigma)"
    assert np.abs(np.array(right)).max() > 1e-4, "the correction does something"


def test_emitter_control_variate_removes_the_count_noise_on_the_light():
    """The default static multi-view render (one film sequence, no halves'
    control variate) with and without the emitter control variate: inside
    the light it removes most of the variance, and elsewhere it does nothing."""
    observers = _rig("grid:3x3:0.05", 64)
    on, _ = _renders(observers, "multiview", 8)
    off, _ = _renders(observers, "multiview", 8, emitter_control_variate=False)
    mean = 0.5 * (on.mean(axis=0) + off.mean(axis=0)).mean(axis=-1)
    bright = mean > 3.0
    inner = bright.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            inner &= np.roll(np.roll(bright, dy, axis=1), dx, axis=2)
    assert inner.sum() >= 20
    var_on = on.var(axis=0, ddof=1).mean(axis=-1)
    var_off = off.var(axis=0, ddof=1).mean(axis=-1)
    print(f"inside the light: variance {var_off[inner].mean():.3g} -> {var_on[inner].mean():.3g}")
    assert var_off[inner].mean() > 10 * var_on[inner].mean()
    dark = ~bright
    for d in (-1, 1):
        dark &= ~np.roll(bright, d, axis=1) & ~np.roll(bright, d, axis=2)
    # The same samples (the same seeds) up to the order of the film's atomic adds.
    np.testing.assert_allclose(on[:, dark], off[:, dark], rtol=1e-5, atol=1e-7)


def test_emitter_bins_in_bands_match_one_wavefront(monkeypatch):
    """Large films trace the corner rays in bands of rows: the same beta."""
    from mvpt.camera import CameraArray
    from mvpt.integrators import emitter_cv

    base = Observer("cam", (0.0, 0.0, 2.0), (0.0, 0.0, 0.0), fov=40, width=16, height=12)
    cameras = CameraArray([base])
    rows, beta = emitter_cv.emitter_bins(_light_edge(), cameras, 4)
    monkeypatch.setattr(emitter_cv, "MAX_LANES", 70)  # two rows of 33 corners a band
    rows_b, beta_b = emitter_cv.emitter_bins(_light_edge(), cameras, 4)
    np.testing.assert_array_equal(rows, rows_b)
    np.testing.assert_array_equal(beta, beta_b)


@pytest.mark.parametrize("broken", [False, True])
def test_weight_sums_with_extra_paths_in_the_edge_band(broken, monkeypatch):
    """The suite's tire (tests/scenes/tire-small) with the gaussian: unshared
    pixels in the edge band, whose groups take the extra paths whole
    (mvpt.integrators.unshared.extra_pixels).  The weight sums are one in
    expectation; with the band's unshared pixels taking them each on its own
    (the broken twin) a drawn film point's share is not its pixel's, and the
    check fails (the image check is too coarse for a few border pixels)."""
    from mvpt.integrators import unshared

    monkeypatch.setattr(unshared, "BROKEN_BAND_PIXELS", broken)
    observers = [replace(o, pixel_filter="gaussian") for o in _scene_rig(TIRE, TIRE_RIG, TIRE_RES)]
    _, sums = _renders(observers, "multiview", 16, _any_scene(TIRE), film_strata="per-pixel")
    z_view, chi2, limit = weight_sum_check(sums)
    failed = z_view > 4.5 or chi2 > limit
    assert failed == broken, f"z {z_view:.1f}, chi2/dof {chi2:.2f} (limit {limit:.2f})"


def test_corner_grids_in_bands_that_cross_views(monkeypatch):
    """The corner rays of several views in one wavefront, in bands of at most
    MAX_LANES rays that split views and span them: the same values, view by
    view, as with every view in one band."""
    from mvpt.camera import CameraArray
    from mvpt.integrators import emitter_cv

    scene = _scene()
    observers = [replace(o, width=8, height=6) for o in _rig("grid:3x1:0.05", 8)]
    cameras = CameraArray(observers)

    def value(si):  # two channels that differ from ray to ray
        return dr.select(si.is_valid(), si.t, 0.0), si.p.x

    whole = dict(emitter_cv.iter_corner_grids(scene, cameras, value, 2))  # one band
    monkeypatch.setattr(emitter_cv, "MAX_LANES", 50)  # a view has 13 x 17 = 221 corners
    banded = list(emitter_cv.iter_corner_grids(scene, cameras, value, 2, [2, 0]))
    assert [k for k, _ in banded] == [2, 0]
    for k, grid in banded:
        assert grid.shape == (13, 17, 2) and np.array_equal(grid, whole[k])
    assert np.unique(whole[0][..., 0]).size > 50  # the rays hit, at many distances
