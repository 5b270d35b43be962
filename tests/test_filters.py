"""The tent pixel filter: tent-filtered pixel integrals, unbiased to the image border.

A static emitting quad over a black background: along a row, pixel q's
value is RADIANCE * integral of tent(x - c_q) over the film x where the quad
is seen, computed here by quadrature.  Both methods must match it within the
standard error of independent runs, the border pixels included; the box
filter on the same scene gives a visibly different (sharper) row, so the test
sees the filter.
"""

from dataclasses import replace

import mitsuba as mi
import numpy as np
import pytest

from mvpt.integrators import render_job
from mvpt.job import RenderSettings
from mvpt.observers import Observer

RUNS = 8
RADIANCE = 2.0
LEFT, RIGHT = -0.75, -0.25  # world x extent of the quad (z = 0)


def _scene():
    T = mi.ScalarTransform4f
    return mi.load_dict(
        {
            "type": "scene",
            "quad": {
                "type": "cube",
                "to_world": T().translate([0.5 * (LEFT + RIGHT), 0, 0]).scale([0.25, 1.0, 1e-4]),
                "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0, 0, 0]}},
                "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [RADIANCE] * 3}},
            },
        }
    )


def _expected(cam: Observer, tent: bool) -> np.ndarray:
    """Row values by quadrature (1024 points per pixel over the filter's support)."""
    tan = np.tan(np.radians(cam.fov) / 2)
    out = []
    for q in range(cam.width):
        lo, hi = (q - 0.5, q + 1.5) if tent else (q, q + 1)
        x = lo + (np.arange(1024) + 0.5) / 1024 * (hi - lo)
        world = -(1 - 2 * x / cam.width) * tan * cam.origin[2]
        seen = (world > LEFT) & (world < RIGHT)
        weight = np.maximum(1 - np.abs(x - (q + 0.5)), 0) if tent else np.ones_like(x)
        out.append(RADIANCE * np.sum(weight * seen) / np.sum(weight))
    return np.array(out)


@pytest.mark.parametrize("method", ["independent", "multiview"])
def test_tent_filter_matches_quadrature(method):
    # The quad's left edge sits near the image's left border (pixel 0 sees it).
    cam = Observer("cam", (0, 0, 1.2), (0, 0, 0), fov=40, width=24, height=6, pixel_filter="tent")
    observers = [cam, replace(cam, name="cam2", origin=(0.02, 0, 1.2), target=(0.02, 0, 0))]
    scene = _scene()
    rows = []
    for r in range(RUNS):
        settings = RenderSettings(method=method, spp=16, seed=r, sampler="independent", max_depth=1)
        images, stats = render_job(scene, observers, settings)
        rows.append(images["cam"][1:5].mean(axis=(0, 2)))
    rows = np.array(rows)
    expected = _expected(cam, tent=True)
    se = rows.std(axis=0, ddof=1) / np.sqrt(RUNS)
    z = (rows.mean(axis=0) - expected) / np.sqrt(se**2 + (1e-3 * RADIANCE) ** 2)
    assert np.abs(z).max() < 4.5, f"max |z| {np.abs(z).max():.1f} at {np.abs(z).argmax()}"
    # The same rows judged against the box-filtered values fail: the test sees the filter.
    z_box = (rows.mean(axis=0) - _expected(cam, tent=False)) / np.sqrt(se**2 + 1e-6)
    assert np.abs(z_box).max() > 4.5
    if method == "multiview":
        assert stats["kept_by_roulette"] > 0
