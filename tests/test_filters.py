"""Pixel filters: filtered pixel integrals, unbiased to the image border.

A static emitting quad over a black background: along a row, pixel q's
value is RADIANCE * the integral of f(x - c_q) over the film x where the quad
is seen (over the film only, renormalised, without sample_border), computed
here by quadrature from the filters' definitions (Mitsuba 3's for the
gaussian).  Both methods must match it within the standard error of
independent runs, the border pixels included: the quad's left edge lies
inside pixel 0, so the border pixels depend on how the filter meets the
film's edge.  The same rows judged against the box filter's values, or
against the other border rule, fail: the test sees the filter.
"""

from dataclasses import replace

import mitsuba as mi
import numpy as np
import pytest

from mvpt.integrators import render_job
from mvpt.job import RenderSettings
from mvpt.observers import Observer

RUNS = 8
SPP = 256
RADIANCE = 2.0
LEFT, RIGHT = -0.415, -0.25  # world x extent of the quad (z = 0): film x 0.6 to 5.1


def _scene():
    T = mi.ScalarTransform4f
    return mi.load_dict(
        {
            "type": "scene",
            "quad": {
                "type": "cube",
                "to_world": T()
                .translate([0.5 * (LEFT + RIGHT), 0, 0])
                .scale([0.5 * (RIGHT - LEFT), 1.0, 1e-4]),
                "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0, 0, 0]}},
                "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [RADIANCE] * 3}},
            },
        }
    )


def _filter(name: str, d: np.ndarray, stddev: float = 0.5) -> np.ndarray:
    """The filter's profile (not normalised), as Mitsuba defines it."""
    if name == "box":
        return (np.abs(d) < 0.5).astype(float)
    if name == "tent":
        return np.maximum(1 - np.abs(d), 0)
    return np.maximum(np.exp(-(d**2) / (2 * stddev**2)) - np.exp(-8.0), 0)


def _expected(cam: Observer, name: str, sample_border: bool = True) -> np.ndarray:
    """Row values by quadrature (4096 points per pixel over the filter's support)."""
    tan = np.tan(np.radians(cam.fov) / 2)
    r = {"box": 0.5, "tent": 1.0}.get(name, 4 * cam.filter_stddev)
    out = []
    for q in range(cam.width):
        x = q + 0.5 + r * (2 * (np.arange(4096) + 0.5) / 4096 - 1)
        world = -(1 - 2 * x / cam.width) * tan * cam.origin[2]
        seen = (world > LEFT) & (world < RIGHT)
        weight = _filter(name, x - (q + 0.5), cam.filter_stddev)
        if not sample_border:
            weight = weight * ((x >= 0) & (x < cam.width))
        out.append(RADIANCE * np.sum(weight * seen) / np.sum(weight))
    return np.array(out)


CASES = [
    ("tent", True, "independent"),
    ("tent", True, "multiview"),
    ("gaussian", True, "independent"),
    ("gaussian", False, "independent"),
    ("gaussian", False, "multiview"),
    ("tent", False, "multiview"),
]


@pytest.mark.parametrize(("name", "sample_border", "method"), CASES)
def test_filter_matches_quadrature(name, sample_border, method):
    cam = Observer(
        "cam", (0, 0, 1.2), (0, 0, 0), fov=40, width=24, height=6, pixel_filter=name,
        sample_border=sample_border,
    )  # fmt: skip
    # The second view's gaussian is another (its stddev read per lane in the kernels).
    cam2 = replace(cam, name="cam2", origin=(0.02, 0, 1.2), target=(0.02, 0, 0), filter_stddev=0.35)
    observers = [cam, cam2]
    scene = _scene()
    rows = []
    for r in range(RUNS):
        settings = RenderSettings(
            method=method, spp=SPP, seed=r, sampler="independent", max_depth=1
        )
        images, stats = render_job(scene, observers, settings)
        rows.append(images["cam"][1:5].mean(axis=(0, 2)))
    rows = np.array(rows)
    se = rows.std(axis=0, ddof=1) / np.sqrt(RUNS)

    def z(expected):
        return (rows.mean(axis=0) - expected) / np.sqrt(se**2 + (1e-3 * RADIANCE) ** 2)

    z_own = np.abs(z(_expected(cam, name, sample_border)))
    assert z_own.max() < 4.5, f"max |z| {z_own.max():.1f} at {z_own.argmax()}"
    # The same rows judged against the box filter's values, and against the
    # other border rule (pixel 0 sees the quad's edge), fail.
    assert np.abs(z(_expected(cam, "box"))).max() > 4.5
    assert np.abs(z(_expected(cam, name, not sample_border))).max() > 4.5
    if method == "multiview":
        assert stats["kept_by_roulette"] > 0


def _emission_rows(
    name: str, seen_emission: float, sample_border: bool = True
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Column means (runs, width) over every row of a 24 x 12 view of the quad
    (it spans the film's height: every row has one expectation), and the stats."""
    cam = Observer(
        "cam", (0, 0, 1.2), (0, 0, 0), fov=40, width=24, height=12, pixel_filter=name,
        sample_border=sample_border,
    )  # fmt: skip
    rows, stats = [], {}
    for r in range(RUNS):
        settings = RenderSettings(
            method="independent", spp=16, seed=r, sampler="independent", max_depth=1,
            seen_emission=seen_emission,
        )  # fmt: skip
        images, stats = render_job(_scene(), [cam], settings)
        rows.append(images["cam"].mean(axis=(0, 2)))
    return np.array(rows), _expected(cam, name, sample_border), stats


def _z(rows: np.ndarray, expected: np.ndarray) -> np.ndarray:
    se = rows.std(axis=0, ddof=1) / np.sqrt(RUNS)
    return np.abs(rows.mean(axis=0) - expected) / np.sqrt(se**2 + (1e-3 * RADIANCE) ** 2)


@pytest.mark.parametrize(("name", "sample_border"), [("tent", True), ("gaussian", False)])
def test_emission_map_with_a_wider_filter(name, sample_border, monkeypatch):
    """The emission seen directly with more film points in the quad's edge
    pixels than elsewhere (a large share): with a wider filter each splat
    weighs the counts' ratio m_q / m_p, and matches quadrature, the edge
    band's traced groups included (the quad's edges cross the band: in its
    left columns, and in the top and bottom rows); without the ratio, or with
    a group's pixels on counts of their own (the broken twins; the second
    only with the gaussian, whose groups are wider than the edge pixels'
    one-pixel growth, so that a group holds unequal counts), the pixels about
    the edge are off."""
    from mvpt.integrators import seen_emission

    # A share large enough that the edge pixels take far more points than the
    # others (76 against 16 at a share of 1; about 1500 here), so a density
    # that mixes their counts is off by more than the noise.
    SHARE = 20.0

    rows, expected, stats = _emission_rows(name, SHARE, sample_border)
    summary = stats["seen_emission"]
    # (16 spp: the points of a pixel that is no edge; the paths' where it sees no emission.)
    assert summary["edge_film_points_per_pixel"] > 1.5 * 16
    assert summary["pixels_left_to_paths"] > 0
    assert 0 < summary["band_pixels_traced"] < summary["band_pixels"]
    z = _z(rows, expected)
    assert z.max() < 4.5, f"max |z| {z.max():.1f} at {z.argmax()}"
    twins = ("BROKEN_TAP_MAP", "BROKEN_GROUP_COUNTS") if name == "gaussian" else ("BROKEN_TAP_MAP",)
    for broken in twins:
        with monkeypatch.context() as m:
            m.setattr(seen_emission, broken, True)
            z = _z(*_emission_rows(name, SHARE, sample_border)[:2])
            assert z.max() > 4.5, f"{broken}: max |z| {z.max():.1f}"


def test_adaptive_keeps_each_edge_group_of_a_wider_filter_on_one_count():
    """Adaptive sampling renders tent and gaussian views as they are; each
    group of a view's edge band (CameraArray.edge_groups: pixels whose film
    points mix) shares one count in every adaptive pass's map, while the
    interior's counts vary (mvpt.adaptive; its unbiasedness and weight-sum
    checks: tests/test_adaptive.py)."""
    from mvpt.camera import CameraArray
    from mvpt.integrators import render_job
    from mvpt.job import RenderSettings
    from mvpt.scene.builtin import get_builtin

    builtin = get_builtin("cornell-glossy")
    scene = mi.load_dict(builtin.build())
    cam = replace(builtin.camera.resized(24, 24), pixel_filter="gaussian")
    settings = RenderSettings(method="independent", spp=16, adaptive=True).validate()
    _, stats = render_job(scene, [cam], settings)
    spp = stats["_maps"]["samples"][cam.name].ravel()  # the passes' totals
    groups = CameraArray([cam]).edge_groups()
    inside = groups < 0
    assert all(np.unique(spp[groups == g]).size == 1 for g in np.unique(groups[~inside]))
    assert np.unique(spp[~inside]).size > 1 and np.unique(spp[inside]).size > 3
