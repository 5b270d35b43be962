"""The film's sums: exact enough however many passes a render takes.

A float32 sum rounds every addition to half a unit in its last place, so a
sum that grows to a million times the values added to it is biased by up to
tens of per cent of them (a constant value is rounded the same way each
time).  The film keeps each pass's sums apart from the passes' before it
(``Film.add_samples``).  Here one pixel takes the same value from 4096 lanes
a pass, 64 passes: summed in one float32, the mean came out 0.37 % high; the
settled sums must give the value to float32 precision over 4096 additions.
"""

import drjit as dr
import mitsuba as mi
import numpy as np

from mvpt.camera import CameraArray
from mvpt.film import Film
from mvpt.observers import Observer

VALUE = 18.3776  # a light's red radiance, as the Cornell box has it
LANES, PASSES = 4096, 64


def test_many_passes_keep_their_mean():
    cams = CameraArray([Observer("cam", (0, 0, 1), (0, 0, 0), width=2, height=2)])
    film = Film(cams, sub_bins=False, weights=False)
    k = dr.zeros(mi.UInt32, LANES)
    x = dr.full(mi.Point2f, 0.5, LANES)  # pixel (0, 0)
    for _ in range(PASSES):
        film.splat(k, x, mi.Color3f(VALUE), 1.0)
        film.add_samples(LANES)  # one sample per lane; the other pixels get none
    mean = film.images()["cam"][0, 0]
    assert np.allclose(mean, VALUE, rtol=1e-4, atol=0), mean / VALUE - 1
    # The sums a checkpoint writes are the same (mvpt.integrators.sums).
    arrays, counters = film.sums()
    assert counters["spp"] == LANES * PASSES
    assert np.allclose(arrays["data"][:3] / counters["spp"], VALUE, rtol=1e-4, atol=0)
