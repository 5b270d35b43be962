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
from mcstats import block_means, chi2_limit, chi2_per_dof, weight_sum_check, zscores

from mvpt.integrators import render_job
from mvpt.job import RenderSettings
from mvpt.observers import Observer, parse_rig
from mvpt.scene.animation import Animation, Keyframe, Track
from mvpt.scene.builtin import get_builtin

RUNS = 8
#: The analytic test's pixel estimates are nearly discrete (a pixel is covered
#: or not at each time step): the spread of 8 runs often underestimates their
#: standard error, and an unbiased estimator gave max |z| up to 15 in groups of
#: 8 runs (1.5 over 64 runs).  In groups of 32: at most 3.5 (8 groups).
ANALYTIC_RUNS = 32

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


#: The multi-view method with the two frames as one technique (the default), and
#: with every frame traced and shifted like any other observer.
METHODS = {
    "independent": ("independent", {}),
    "multiview": ("multiview", {}),
    "multiview-shifted": ("multiview", {"merge_coincident": False}),
}


@pytest.mark.parametrize("variant", list(METHODS))
def test_analytic_motion_blur(variant):
    method, options = METHODS[variant]
    scene, anim = _sliding_quad()
    cam = Observer("cam", (0, 0, 2.0), (0, 0, 0), fov=40, width=48, height=8)
    # Two overlapping exposures, so that the multi-view method shares between them.
    observers = [replace(cam, name="a", t0=0.0, t1=0.75), replace(cam, name="b", t0=0.25, t1=1.0)]
    runs = []
    for r in range(ANALYTIC_RUNS):
        settings = RenderSettings(
            method=method, spp=16, seed=r, sampler="independent", max_depth=1, multiview=options
        )
        images, stats = render_job(scene, observers, settings, animation=anim)
        runs.append([images[o.name][3:5].mean(axis=(0, 2)) for o in observers])  # rows at y ~ 0
    runs = np.array(runs)  # (R, 2, W)
    for v, o in enumerate(observers):
        expected = _expected_row(o, o.t0, o.t1)
        # Standard error from the runs, floored at the quadrature error of the
        # analytic row (256 points per pixel: below 1e-3 of the radiance).
        mean = runs[:, v].mean(axis=0)
        se = runs[:, v].std(axis=0, ddof=1) / np.sqrt(ANALYTIC_RUNS)
        z = (mean - expected) / np.sqrt(se**2 + (1e-3 * RADIANCE) ** 2)
        assert np.abs(z).max() < 4.5, f"{o.name}: max |z| {np.abs(z).max():.1f}"
        # The blur is really there: partially covered pixels exist and match.
        partial = (expected > 0.1 * RADIANCE) & (expected < 0.9 * RADIANCE)
        assert partial.sum() >= 10
    if variant == "multiview":  # merged: every path splatted into both frames where open
        assert stats["kept_by_roulette"] == 0 and stats["contributions_per_path"] > 1.3
    if variant == "multiview-shifted":
        assert stats["kept_by_roulette"] > 0 and stats["shared_outside_shutter"] == 0


def _moving_cubes_frames(shutter: float, eyes: bool = False):
    """Three frames of the still camera (of each eye of a stereo pair with ``eyes``)."""
    builtin = get_builtin("cornell-moving-cubes")
    base = replace(builtin.camera, width=32, height=32)
    if not eyes:
        return builtin, parse_rig(f"frames:3:3:{shutter}", base)
    cams = [replace(c, name=f"eye{i}") for i, c in enumerate(parse_rig("stereo:0.065", base))]
    return builtin, [f for c in cams for f in parse_rig(f"frames:3:3:{shutter}", c)]


def _runs(builtin, observers, method, spp, seed0, control_variate=True, options=None, **kw):
    """RUNS renders: images (R, K, H, W, 3), the last stats, weight sums (R, K, H, W, 1)."""
    scene = mi.load_dict(builtin.build())
    out, sums, stats = [], [], None
    for r in range(RUNS):
        settings = RenderSettings(
            method=method,
            spp=spp,
            seed=seed0 + r,
            sampler="independent",
            control_variate=control_variate,
            multiview=options or {},
        )
        images, stats = render_job(scene, observers, settings, animation=builtin.animation(), **kw)
        out.append(np.stack([images[o.name] for o in observers]))
        sums.append(np.stack([stats["_weight_sums"][o.name][..., None] for o in observers]))
    return np.stack(out), stats, np.stack(sums)


def _check(runs, ref):
    zv = zscores(runs.mean(axis=(2, 3)), ref.mean(axis=(2, 3)))
    blocks = np.stack([[block_means(v, 4) for v in r] for r in runs])
    ref_blocks = np.stack([[block_means(v, 4) for v in r] for r in ref])
    zb = zscores(blocks, ref_blocks)
    return float(np.abs(zv).max()), chi2_per_dof(zb), chi2_limit(zb.size, RUNS)


#: Multi-view variants on overlapping shutters: the frames merged into one
#: technique (default), every frame shifted like any other observer, and two
#: eyes x three frames (frames merged per eye, paths shifted between the eyes;
#: the light seen directly not shared, so that unshared paths fan out too).
VARIANTS = {
    "merged": (False, {}),
    "shifted": (False, {"merge_coincident": False}),
    "stereo-frames": (True, {"share_emitters": False}),
}


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_moving_cubes_multiview_is_unbiased_and_sharing_across_closed_shutters_is_not(variant):
    eyes, options = VARIANTS[variant]
    builtin, observers = _moving_cubes_frames(shutter=2, eyes=eyes)
    ref, _, _ = _runs(builtin, observers, "independent", 48, 1000)
    runs, stats, sums = _runs(builtin, observers, "multiview", 8, 0, options=options)
    assert stats["passes"] == 2 and stats["control_variate"]["applied"]
    z_view, chi2, limit = _check(runs, ref)
    assert z_view < 4.5 and chi2 < limit, f"z {z_view:.1f}, chi2 {chi2:.2f} >= {limit:.2f}"
    # The weight sums are unbiased too (the control variate would hide most of
    # a weight's bias in the images: a fan-out that misses the unshared paths
    # passes the image check with it, and fails here with chi2/dof 17).
    z_view, chi2, limit = weight_sum_check(sums)
    assert z_view < 4.5 and chi2 < limit, f"weight sums: z {z_view:.1f}, chi2 {chi2:.2f}"
    assert stats["shared_outside_shutter"] == 0 and stats["contributions_per_path"] > 1.4
    assert stats["nonfinite_samples"] == 0  # (a 0 / 0 once dropped 1 % of the weight)
    # Merged frames reach each other without the shift (no roulette); the
    # shifted frames and the two eyes go through it.
    assert (stats["kept_by_roulette"] > 0) == (variant != "merged")

    # The broken variant without the weight-sum control variate, which would
    # undo part of its bias (its weight sums are off: that alone gives it away).
    broken, stats_b, _ = _runs(
        builtin, observers, "multiview", 8, 0, False, options, broken_time=True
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


def test_coincident_frames_form_groups_with_one_open_leader_each():
    from mvpt.integrators.timing import coincidence_groups, time_steps

    _, observers = _moving_cubes_frames(shutter=2, eyes=True)  # 2 eyes x 3 frames
    groups = coincidence_groups(observers)
    assert list(groups) == [0, 0, 0, 1, 1, 1]
    rng = np.random.default_rng(3)
    for step in time_steps(observers, 40, rng, groups=groups):
        K = len(observers)
        receivers = np.array(step.receivers).reshape(step.R, K)
        for g in (0, 1):
            members = np.flatnonzero(groups == g)
            open_members = members[step.open_host[members]]
            leaders = members[step.traced_host[members]]
            assert len(leaders) == (1 if len(open_members) else 0)
            if len(leaders):
                assert step.open_host[leaders[0]] and step.shares_host[leaders[0]]
                got = receivers[:, leaders[0]]
                assert sorted(got[got < K]) == sorted(open_members)
                assert step.receiver_count_host[leaders[0]] == len(open_members)
        assert not (step.traced_host & ~step.open_host).any()


def test_disjoint_shutters_give_each_frame_its_own_film_sequence():
    """Film-point streams: per group where members' shutters overlap (one path
    reaches several open frames), per observer where they never do (shutter
    <= 1), as for the independent method."""
    from mvpt.integrators.timing import coincidence_groups, film_streams

    for shutter, merged in ((0.5, False), (1, False), (2, True)):
        _, observers = _moving_cubes_frames(shutter=shutter, eyes=True)
        groups = coincidence_groups(observers)
        streams = film_streams(observers, groups)
        assert list(streams) == (list(groups) if merged else list(range(len(observers))))
    assert list(film_streams(observers, None)) == list(range(len(observers)))


def test_stratified_film_offsets_are_uniform_and_cover_the_pixel_evenly():
    import drjit as dr

    from mvpt.integrators.wavefront import stratified_offsets

    pixels, n = 4096, 16
    pixel = dr.tile(dr.arange(mi.UInt32, pixels), n)
    index = dr.repeat(dr.arange(mi.UInt32, n), pixels)  # a pixel's first n samples
    u = stratified_offsets(pixel, mi.UInt32(3), index, pass_seed=12345)
    ux = np.array(u.x).reshape(n, pixels)
    uy = np.array(u.y).reshape(n, pixels)
    assert ux.min() >= 0 and ux.max() < 1 and uy.min() >= 0 and uy.max() < 1
    # One in each cell of the 4 x 4 grid (a (0, 4, 2)-net).
    cells = (ux * 4).astype(int) * 4 + (uy * 4).astype(int)
    assert (np.sort(cells, axis=0) == np.arange(16)[:, None]).all()
    for inside in (ux < 0.37, ux + 0.4 * uy < 0.5, (ux < 0.3) & (uy < 0.7)):
        # Unbiased: a region's area from one sample per pixel (mean over pixels)...
        area = inside.mean()
        z = (inside[5].mean() - area) / np.sqrt(area * (1 - area) / pixels)
        assert abs(z) < 4.5, z
        # ... and the n samples of a pixel estimate it with far less variance
        # than n independent ones would, area (1 - area) / n.
        assert inside.mean(axis=0).var() < 0.25 * area * (1 - area) / n


@pytest.mark.parametrize(
    ("traced", "spp", "expected"),
    [(16384, 16, 4), (32768, 16, 2), (1 << 20, 16, 1), (1024, 64, 8), (1024, 6, 3), (1024, 1, 1)],
)
def test_samples_per_time_step(traced, spp, expected):
    from mvpt.integrators.schedule import samples_per_step

    assert samples_per_step(traced, spp) == expected


def test_time_steps_are_stratified_within_and_across_passes():
    from mvpt.integrators.timing import pass_times

    n, passes = 5, 8
    rng = np.random.default_rng(0)
    worst_golden, worst_jitter, offsets = 0, 0, []
    for _ in range(200):
        shifts = rng.random(n)
        u = np.concatenate([pass_times(p, shifts) for p in range(passes)])
        # Within a pass: one time in each of the n strata.
        assert (np.floor(pass_times(3, shifts) * n) == np.arange(n)).all()
        offsets.append(pass_times(0, shifts)[0] * n)
        # Across passes: the union holds at most 2 times in each of n * passes
        # fine strata (independent jitter per pass often puts 3 or more in one).
        fine = np.bincount((u * n * passes).astype(int), minlength=n * passes)
        worst_golden = max(worst_golden, fine.max())
        jitter = np.concatenate([(np.arange(n) + rng.random(n)) / n for _ in range(passes)])
        worst_jitter = max(worst_jitter, np.bincount((jitter * n * passes).astype(int)).max())
    assert worst_golden <= 2 and worst_jitter >= 4
    # Each time is uniform on its stratum: the offsets are uniform on [0, 1).
    assert abs(np.mean(offsets) - 0.5) < 4.5 * np.sqrt(1 / 12 / len(offsets))
