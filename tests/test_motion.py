"""Motion blur and sharing in time (paper section 4.1.2).

* An analytic case: an emitting quad slides at constant speed in front of a
  black background; a pixel's value is the radiance times the fraction of the
  exposure during which the quad covers it.  Both methods must match it within
  the standard error of independent runs.
* cornell-moving-cubes, a few frames with overlapping shutters: the multi-view
  method against a high-spp independent reference; the broken variant that
  shares a path with frames whose shutter is closed at its time fails.
* No contribution crosses disjoint shutters; the geometry is back as loaded.
"""

from dataclasses import replace

import mitsuba as mi
import numpy as np
import pytest
from mcstats import block_means, chi2_limit, chi2_per_dof, zscores

from mvpt.integrators import render_job
from mvpt.job import RenderSettings
from mvpt.observers import Observer, parse_rig
from mvpt.scene.animation import Animation, Keyframe, Track
from mvpt.scene.builtin import get_builtin

RUNS = 8

# The sliding quad: half-width 0.25, centre x(t) = -0.5 + t over t in [0, 1].
HALF = 0.25
RADIANCE = 2.0


def _sliding_quad():
    T = mi.ScalarTransform4f
    scene = mi.load_dict(
        {
            "type": "scene",
            # A mesh (a very flat cube), so that moving it rewrites vertex arrays:
            # shapes moved through to_world (rectangle, sphere) are baked into
            # the kernels and would recompile them at every time step.
            "quad": {
                "type": "cube",
                "to_world": T().translate([-0.5, 0, 0]).scale([HALF, HALF, 1e-4]),
                "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0, 0, 0]}},
                "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [RADIANCE] * 3}},
            },
        }
    )
    anim = Animation(tracks=(Track("quad", (Keyframe(0.0), Keyframe(1.0, translate=(1, 0, 0)))),))
    return scene, anim


def _expected_row(cam: Observer, t0: float, t1: float) -> np.ndarray:
    """Analytic pixel values along a row through the quad's middle (y = 0).

    The ray through film x hits z = 0 at X(x); the quad covers it while
    |X + 0.5 - t| < HALF, i.e. for t in [X + 0.5 - HALF, X + 0.5 + HALF]; the box
    shutter averages over [t0, t1].  Averaged over 256 positions across each pixel.
    """
    tan = np.tan(np.radians(cam.fov) / 2)
    dist = cam.origin[2]
    sub = (np.arange(cam.width * 256) + 0.5) / 256
    X = -(1 - 2 * sub / cam.width) * tan * dist  # image x grows to the right = world +x here
    lo = np.clip(X + 0.5 - HALF, t0, t1)
    hi = np.clip(X + 0.5 + HALF, t0, t1)
    covered = (hi - lo) / (t1 - t0)
    return RADIANCE * covered.reshape(cam.width, 256).mean(axis=1)


@pytest.mark.parametrize("method", ["independent", "multiview"])
def test_analytic_motion_blur(method):
    scene, anim = _sliding_quad()
    cam = Observer("cam", (0, 0, 2.0), (0, 0, 0), fov=40, width=48, height=8)
    # Two overlapping exposures, so that the multi-view method shares between them.
    observers = [replace(cam, name="a", t0=0.0, t1=0.75), replace(cam, name="b", t0=0.25, t1=1.0)]
    runs = []
    for r in range(RUNS):
        settings = RenderSettings(method=method, spp=16, seed=r, sampler="independent", max_depth=1)
        images, stats = render_job(scene, observers, settings, animation=anim)
        runs.append([images[o.name][3:5].mean(axis=(0, 2)) for o in observers])  # rows at y ~ 0
    runs = np.array(runs)  # (R, 2, W)
    for v, o in enumerate(observers):
        expected = _expected_row(o, o.t0, o.t1)
        # Standard error from the runs, floored at the quadrature error of the
        # analytic row (256 points per pixel: below 1e-3 of the radiance).
        mean = runs[:, v].mean(axis=0)
        se = runs[:, v].std(axis=0, ddof=1) / np.sqrt(RUNS)
        z = (mean - expected) / np.sqrt(se**2 + (1e-3 * RADIANCE) ** 2)
        assert np.abs(z).max() < 4.5, f"{o.name}: max |z| {np.abs(z).max():.1f}"
        # The blur is really there: partially covered pixels exist and match.
        partial = (expected > 0.1 * RADIANCE) & (expected < 0.9 * RADIANCE)
        assert partial.sum() >= 10
    if method == "multiview":
        assert stats["kept_by_roulette"] > 0 and stats["shared_outside_shutter"] == 0


def _moving_cubes_frames(shutter: float):
    builtin = get_builtin("cornell-moving-cubes")
    base = replace(builtin.camera, width=32, height=32)
    return builtin, parse_rig(f"frames:3:3:{shutter}", base)


def _runs(builtin, observers, method, spp, seed0, control_variate=True, **kw):
    scene = mi.load_dict(builtin.build())
    out, stats = [], None
    for r in range(RUNS):
        settings = RenderSettings(
            method=method,
            spp=spp,
            seed=seed0 + r,
            sampler="independent",
            control_variate=control_variate,
        )
        images, stats = render_job(scene, observers, settings, animation=builtin.animation(), **kw)
        out.append(np.stack([images[o.name] for o in observers]))
    return np.stack(out), stats


def _check(runs, ref):
    zv = zscores(runs.mean(axis=(2, 3)), ref.mean(axis=(2, 3)))
    blocks = np.stack([[block_means(v, 4) for v in r] for r in runs])
    ref_blocks = np.stack([[block_means(v, 4) for v in r] for r in ref])
    zb = zscores(blocks, ref_blocks)
    return float(np.abs(zv).max()), chi2_per_dof(zb), chi2_limit(zb.size, RUNS)


def test_moving_cubes_multiview_is_unbiased_and_sharing_across_closed_shutters_is_not():
    builtin, observers = _moving_cubes_frames(shutter=2)
    ref, _ = _runs(builtin, observers, "independent", 48, 1000)
    runs, stats = _runs(builtin, observers, "multiview", 8, 0)
    assert stats["passes"] == 2 and stats["control_variate"]["applied"]
    z_view, chi2, limit = _check(runs, ref)
    assert z_view < 4.5 and chi2 < limit, f"z {z_view:.1f}, chi2 {chi2:.2f} >= {limit:.2f}"
    assert stats["kept_by_roulette"] > 0 and stats["shared_outside_shutter"] == 0

    # The broken variant without the weight-sum control variate, which would
    # undo part of its bias (its weight sums are off: that alone gives it away).
    broken, stats_b = _runs(
        builtin, observers, "multiview", 8, 0, control_variate=False, broken_time=True
    )
    assert stats_b["shared_outside_shutter"] > 0
    z_view_b, chi2_b, _ = _check(broken, ref)
    assert z_view_b > 4.5 or chi2_b > limit, f"broken passed: z {z_view_b:.1f}, chi2 {chi2_b:.2f}"


def test_disjoint_shutters_share_nothing_and_geometry_is_restored():
    builtin, observers = _moving_cubes_frames(shutter=0.5)
    scene = mi.load_dict(builtin.build())
    params = mi.traverse(scene)
    before = np.array(params["cube-translating.vertex_positions"])
    settings = RenderSettings(method="multiview", spp=4, sampler="independent")
    _, stats = render_job(scene, observers, settings, animation=builtin.animation())
    assert stats["kept_by_roulette"] == 0 and stats["contributions_per_path"] == 1.0
    assert stats["shared_outside_shutter"] == 0 and stats["seconds_setting_geometry"] > 0
    after = np.array(mi.traverse(scene)["cube-translating.vertex_positions"])
    assert np.array_equal(before, after)
