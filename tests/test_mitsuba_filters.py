"""XML films' pixel filters against Mitsuba's own render of the same file.

tests/scenes/filter-edges: lights seen directly with edges on the 8 x 8
blocks' boundaries and half a pixel from the film's edges, a dim sky, a lit
ball.  Per film filter (box, tent, Mitsuba's default gaussian; the film's
``sample_border`` is Mitsuba's default, false), mvpt's render of the file's
camera and Mitsuba's ``path`` (mi.render) are rendered RUNS times with
independent seeds; their 8 x 8 block means must agree within the standard
error from the runs (chi-square per dof under its limit).  The same check
fails for mvpt's box filter on a tent film (the issue's "tried
as a new user would") and for the whole filter at the border
(``sample_border = true``) on a film without it: the check sees both.
"""

from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import mitsuba as mi
import numpy as np
import pytest
from mcstats import block_means, chi2_limit, chi2_per_dof, zscores
from scenes import scene_cache

from mvpt.integrators import render_job
from mvpt.job import RenderSettings
from mvpt.scene.loader import load_scene

XML = str(Path(__file__).parent / "scenes" / "filter-edges" / "scene.xml")
RUNS, SPP, DEPTH = 8, 64, 3
#: Floor of the standard errors: blocks of sky only are exact up to float32 rounding.
FLOOR = 1e-4


@scene_cache
def _loaded(rfilter: str):
    return load_scene(XML, {"rfilter": rfilter})


@lru_cache(maxsize=3)
def _mitsuba(rfilter: str) -> np.ndarray:
    """(RUNS, blocks y, blocks x, 3): Mitsuba's path integrator, the file's film."""
    loaded = _loaded(rfilter)
    integrator = mi.load_dict({"type": "path", "max_depth": DEPTH})
    sensor = loaded.scene.sensors()[0]
    runs = [
        mi.render(loaded.scene, sensor=sensor, integrator=integrator, spp=SPP, seed=1000 + s)
        for s in range(RUNS)
    ]
    return np.stack([block_means(np.array(r), 8) for r in runs])


def _mvpt(rfilter: str, **change) -> np.ndarray:
    loaded = _loaded(rfilter)
    cam = replace(loaded.cameras[0], **change)
    runs = []
    for s in range(RUNS):
        settings = RenderSettings(
            method="independent", spp=SPP, seed=s, sampler="independent", max_depth=DEPTH
        )
        runs.append(render_job(loaded.scene, [cam], settings)[0][cam.name])
    return np.stack([block_means(r, 8) for r in runs])


def _chi2(rfilter: str, **change) -> tuple[float, float]:
    z = zscores(_mvpt(rfilter, **change), _mitsuba(rfilter), floor=FLOOR)
    return chi2_per_dof(z), chi2_limit(z.size, RUNS)


@pytest.mark.slow
@pytest.mark.parametrize("rfilter", ["box", "tent", "gaussian"])
def test_film_filter_matches_mitsuba(rfilter):
    cam = _loaded(rfilter).cameras[0]
    assert (cam.pixel_filter, cam.sample_border) == (rfilter, False)
    chi2, limit = _chi2(rfilter)
    assert chi2 < limit, f"{rfilter}: 8x8 blocks chi2/dof {chi2:.2f} >= {limit:.2f}"


@pytest.mark.slow
@pytest.mark.parametrize(
    ("rfilter", "change"),
    [
        ("tent", {"pixel_filter": "box"}),
        ("gaussian", {"sample_border": True}),
    ],
    ids=["box-on-tent", "whole-filter-at-the-border"],
)
def test_another_filter_fails_the_check(rfilter, change):
    chi2, limit = _chi2(rfilter, **change)
    assert chi2 > 4 * limit, f"{change} on a {rfilter} film passed: chi2/dof {chi2:.2f}"
