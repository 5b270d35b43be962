"""Adaptive sampling: unbiased with the sample map, and the map follows the error.

The unbiasedness cases reuse the multi-view tests' machinery (R independent
runs against a higher-spp independent reference, view means and 4x4 block
means).  The broken variant keeps the non-uniform map but puts uniform
densities into the weights, and fails the same check.
"""

from dataclasses import replace

import mitsuba as mi
import numpy as np
import pytest
from mcstats import block_means, chi2_limit, chi2_per_dof, zscores
from test_multiview import RES, RUNS, TIRE_CASE, _reference, _rig, _scene

from mvpt.api import RenderResult
from mvpt.integrators import render_job
from mvpt.io import read_exr
from mvpt.job import RenderSettings
from mvpt.observers import Observer

SPP = 16


def _adaptive_runs(name, observers, method, broken=False, control_variate=True):
    runs, stats = [], None
    for r in range(RUNS):
        settings = RenderSettings(
            method=method,
            spp=SPP,
            seed=r,
            sampler="multijitter",
            adaptive=True,
            control_variate=control_variate,
        )
        images, stats = render_job(_scene(name), list(observers), settings, broken_density=broken)
        runs.append([images[o.name] for o in observers])
    return runs, stats


def _compare(name, rig, method, broken=False, control_variate=True, res=RES, pixel_filter="box"):
    observers = tuple(replace(o, pixel_filter=pixel_filter) for o in _rig(name, rig, res))
    ref = _reference(name, observers)
    runs, stats = _adaptive_runs(name, observers, method, broken, control_variate)
    counts = stats["_maps"]["samples"][observers[0].name]
    assert counts.max() > 2 * counts.min(), "the sample map did not adapt"
    zv, zb = [], []
    for v in range(len(observers)):
        a = np.stack([r[v] for r in runs])
        b = np.stack([r[v] for r in ref])
        zv.append(zscores(a.mean(axis=(1, 2)), b.mean(axis=(1, 2))))
        blocks_a = np.stack([block_means(x, 4) for x in a])
        blocks_b = np.stack([block_means(x, 4) for x in b])
        zb.append(zscores(blocks_a, blocks_b).ravel())
    zb = np.concatenate(zb)
    return float(np.abs(np.concatenate(zv)).max()), chi2_per_dof(zb), chi2_limit(zb.size, RUNS)


@pytest.mark.parametrize("name, rig, res", [("cornell-glossy", "grid:3x3:0.05", RES), TIRE_CASE])
def test_adaptive_multiview_is_unbiased(name, rig, res):
    z_view, chi2, limit = _compare(name, rig, "multiview", res=res)
    assert z_view < 4.5 and chi2 < limit, f"z {z_view:.1f}, chi2 {chi2:.2f} >= {limit:.2f}"


def test_adaptive_independent_is_unbiased():
    z_view, chi2, limit = _compare("cornell-box", "stereo:0.065", "independent")
    assert z_view < 4.5 and chi2 < limit, f"z {z_view:.1f}, chi2 {chi2:.2f} >= {limit:.2f}"


def test_uniform_densities_with_an_adaptive_map_are_detected():
    """Without the weight-sum control variate, which would undo most of this
    bias (the weight sums then follow the map, n(p) / n_ref instead of 1, and
    the correction divides that out): the densities are what is tested here.
    Their weight sums give them away outright."""
    z_view, chi2, limit = _compare(
        "cornell-glossy", "grid:3x3:0.05", "multiview", broken=True, control_variate=False
    )
    assert z_view > 4.5 or chi2 > limit, f"broken weights passed: z {z_view:.1f}, chi2 {chi2:.2f}"
    observers = _rig("cornell-glossy", "grid:3x3:0.05")
    spread = {}
    for broken in (False, True):
        settings = RenderSettings(method="multiview", spp=SPP, seed=0, adaptive=True)
        _, stats = render_job(_scene("cornell-glossy"), observers, settings, broken_density=broken)
        spread[broken] = stats["control_variate"]["weight_sum_rms_deviation"]
    # Measured: 0.084 (right densities: the shared counts vary), 0.226 (broken).
    assert spread[True] > 2 * spread[False], f"weight-sum spread {spread}"


def _checkerboard_map(monkeypatch):
    """Every adaptive pass's map 1 and 16 samples on alternate pixels (through
    SampleMap.set_counts, so that each edge band still gets one count): the
    densities vary as much as a map lets them, at the film's edge too."""
    from mvpt import adaptive

    def checkerboard(self, rel_error, mean_spp):
        n = np.where(np.arange(rel_error.size) % 2 == 0, 1.0, 16.0)
        self.set_counts(n)

    monkeypatch.setattr(adaptive.SampleMap, "set_from_error", checkerboard)


@pytest.mark.parametrize("pixel_filter", ["tent", "gaussian"])
def test_adaptive_with_a_wider_filter_is_unbiased(pixel_filter, monkeypatch):
    """Interior film points uniform on each pixel's square, the edge band on
    one count (mvpt.adaptive): the density at x is n(p(x)) cover(x) / n_ref.
    Without the weight-sum control variate, which would undo a density off
    by one factor in a pixel."""
    _checkerboard_map(monkeypatch)
    z_view, chi2, limit = _compare(
        "cornell-glossy", "stereo:0.065", "multiview", control_variate=False,
        pixel_filter=pixel_filter,
    )  # fmt: skip
    assert z_view < 4.5 and chi2 < limit, f"z {z_view:.1f}, chi2 {chi2:.2f} >= {limit:.2f}"


@pytest.mark.parametrize("broken", [False, True])
def test_adaptive_weight_sums_with_a_wider_filter(broken, monkeypatch):
    """The weights' own check (tests/test_control_variate.py), sharper than
    the images' at the film's edge: with the gaussian and the checkerboard map
    the weight sums are one in expectation; with the edge band's pixels left
    on counts of their own (the edge pixels' film points, drawn from the
    filter, land in neighbours of another density) they are not (measured:
    z 8.2, chi2/dof 41.6 against a limit of 2.0)."""
    from test_control_variate import _renders, weight_sum_check
    from test_control_variate import _rig as box_rig

    from mvpt import adaptive

    _checkerboard_map(monkeypatch)
    monkeypatch.setattr(adaptive, "BROKEN_BAND", broken)
    observers = box_rig("grid:3x3:0.05", 24, "gaussian")
    _, sums = _renders(observers, "multiview", 16, adaptive=True, film_strata="per-pixel")
    assert sums.std() > 1e-3, "the weight sums do vary: the check has something to check"
    z_view, chi2, limit = weight_sum_check(sums)
    print(f"broken {broken}: z {z_view:.2f} chi2 {chi2:.2f} (limit {limit:.2f})")
    assert (z_view > 4.5 or chi2 > limit) == broken, f"z {z_view:.1f}, chi2 {chi2:.2f}"


def _bokeh_scene():
    """A flat wall in focus under a uniform sky, and a tiny bright bulb far out of focus.

    The bulb's bokeh disk is noisy (lens samples hit or miss it), the wall is not.
    """
    T = mi.ScalarTransform4f
    return mi.load_dict(
        {
            "type": "scene",
            "sky": {"type": "constant", "radiance": {"type": "rgb", "value": [1, 1, 1]}},
            "wall": {"type": "rectangle", "to_world": T().scale(3), "bsdf": {"type": "diffuse"}},
            "bulb": {
                "type": "sphere",
                "center": [0.5, 0.3, 1.5],
                "radius": 0.02,
                "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [400, 400, 400]}},
            },
        }
    )


def test_the_map_follows_the_error():
    cam = Observer(
        "cam",
        (0, 0, 3),
        (0, 0, 0),
        fov=40,
        width=48,
        height=48,
        aperture_radius=0.08,
        focus_distance=3.0,
    )
    other = replace(cam, name="cam2", origin=(0.05, 0, 3), target=(0.05, 0, 0))
    settings = RenderSettings(method="multiview", spp=32, sampler="independent", adaptive=True)
    images, stats = render_job(_bokeh_scene(), [cam, other], settings)
    counts = stats["_maps"]["samples"]["cam"]
    value = images["cam"].mean(axis=-1)
    bokeh, wall = value > 1.5, value < 1.2
    assert bokeh.sum() >= 10 and wall.sum() > 1000
    assert counts[bokeh].mean() > 2.0 * counts[wall].mean()
    errors = stats["adaptive_sampling"]["errors_per_pass"]
    assert len(errors) == stats["passes"] - 1 and all(e > 0 for e in errors)


def test_target_error_stops_early_and_maps_are_written(tmp_path):
    scene = _scene("cornell-box")
    obs = list(_rig("cornell-box", "stereo:0.065"))
    settings = RenderSettings(method="independent", spp=400, adaptive=True, target_error=10.0)
    images, stats = render_job(scene, obs, settings)
    assert stats["passes"] == 2  # the pilot's estimate already meets the target
    maps = stats.pop("_maps")
    RenderResult(observers=obs, images=images, stats=stats, maps=maps).save(tmp_path)
    err = read_exr(tmp_path / "adaptive" / f"{obs[0].name}-error.exr")
    assert err.shape == (obs[0].height, obs[0].width, 3) and np.isfinite(err).all()
    assert (tmp_path / "adaptive" / f"{obs[0].name}-samples.png").stat().st_size > 1000


def test_adaptive_film_sequences_count_each_pixels_samples():
    """Adaptive passes continue each pixel's film sequence in its half film:
    the per-pixel counters of the two halves add up to the samples taken."""
    from mvpt.integrators import Renderer

    observers = _rig("cornell-box", "stereo:0.065")
    settings = RenderSettings(
        method="independent", spp=16, adaptive=True, sampler="independent"
    ).validate()
    renderer = Renderer(_scene("cornell-box"), list(observers), settings, None, False, False)
    renderer.run(False)
    a, b = renderer.adaptive_sampler.pixel_counters
    assert a.min() >= 4 and b.min() >= 4  # the two uniform pilot passes of 4 spp
    assert np.array_equal(a.astype(np.int64) + b, renderer.sample_map.total.astype(np.int64))
    assert a.max() > 2 * a.min(), "the map did not adapt"
