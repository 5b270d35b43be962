"""The multi-view estimator is unbiased; broken weights are caught.

Every case renders R independent runs of the multi-view method and R runs of
a higher-spp independent reference (ours, itself checked against Mitsuba's
``path`` in test_independent.py), at 32x32.  Per view and per 4x4 block, the
difference of the means divided by the standard error measured from the runs
must look like N(0, 1): every view mean within 4.5 sigma (27 to 75 of them
per case) and the block chi-square per degree of freedom under its limit.

The broken variants below (visibility left out of the denominator, the sum
over the selected observers only) fail the same check: see
test_broken_weights_are_detected; so do a broken seen-emission estimator,
unshared paths not divided by their map, view patterns with a fixed shift and the first
vertex's Sobol samples scrambled alike everywhere.

A scene is a built-in name or the path of a Mitsuba XML file (its first
sensor is the rig's base camera).  Besides the built-in boxes, the cases
parametrised on scenes run on TIRE, a small copy of the suite's `tire`
(tests/scenes/tire-small: twosided principled BSDFs with bitmap textures, a
string of small area lights, a constant sky) at TIRE_RES.  (These image
checks run with the weight-sum control variate, which undoes MIS weights
that are all off by one factor; tests/test_control_variate.py checks the
weights' sums themselves, on the tire too.)
"""

from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import mitsuba as mi
import numpy as np
import pytest
from mcstats import compare_views, zscores
from scenes import builtin_views, fibonacci_views, scene_cache

from mvpt.integrators import render_job
from mvpt.job import RenderSettings
from mvpt.observers import Observer, parse_rig
from mvpt.scene.builtin import get_builtin
from mvpt.scene.loader import load_scene
from mvpt.scene.target import look_at_point

RUNS = 8
SPP_MULTIVIEW = 16
SPP_REFERENCE = 144
RES = 32

#: The suite's `tire`, made small: its camera is ~100 units from the tire.
TIRE = str(Path(__file__).parent / "scenes" / "tire-small" / "scene.xml")
TIRE_RES = 16
#: Its rig: 3 x 3 views 1 unit apart (about 1% of the distance to the tire).
TIRE_RIG = "grid:3x3:1.0"
#: The tire's (name, rig, res) for the cases parametrised on scenes.
TIRE_CASE = pytest.param(TIRE, TIRE_RIG, TIRE_RES, id=f"tire-small-{TIRE_RIG}")

#: A closed object of built-in shapes (tests/scenes/closed-object), for sphere rigs.
CLOSED = str(Path(__file__).parent / "scenes" / "closed-object" / "scene.xml")


def closed_sphere(n: int = 14, res: int = 16) -> tuple[Observer, ...]:
    """n views on a Fibonacci sphere around CLOSED: each sees a fraction of the others' points."""
    return tuple(fibonacci_views(n, 3.2, (0.1, 0.2, 0.05), res, fov=40.0))


@scene_cache
def _loaded(name: str) -> tuple[mi.Scene, Observer]:
    """(scene, base camera) of a built-in name or of an XML file's path (its first sensor)."""
    if name.endswith(".xml"):
        loaded = load_scene(name)
        return loaded.scene, loaded.cameras[0]
    builtin = get_builtin(name)
    return mi.load_dict(builtin.build()), builtin.camera


def _scene(name: str) -> mi.Scene:
    return _loaded(name)[0]


def _rig(name: str, rig: str, res: int = RES) -> tuple[Observer, ...]:
    """The rig around the scene's camera at res x res; rigs that turn about a point
    turn about the one it looks at (mvpt.scene.target), as mvpt.api's do."""
    scene, base = _loaded(name)
    target = look_at_point(scene, base, aimed=not name.endswith(".xml")).point
    return tuple(parse_rig(rig, base.resized(res, res), target=target))


def _runs(
    name,
    observers,
    method,
    spp,
    seed0,
    control_variate=True,
    seen_emission=0.03,
    vertex_strata=True,
    **multiview,
) -> np.ndarray:
    """(runs, views, H, W, 3) for views of equal size, else a list per run."""
    out = []
    for r in range(RUNS):
        settings = RenderSettings(
            method=method,
            spp=spp,
            seed=seed0 + r,
            sampler="multijitter",
            control_variate=control_variate,
            seen_emission=seen_emission,
            vertex_strata=vertex_strata,
            multiview=multiview,
        )
        images, _ = render_job(_scene(name), list(observers), settings)
        out.append([images[o.name] for o in observers])
    return out


@lru_cache(maxsize=16)
def _reference(name, observers):
    """The paths' own estimate of everything, the emission seen directly
    included, with the sampler's samples at the first vertex: independent of
    the seen-emission estimator and of the Sobol vertex samples the others use."""
    return _runs(
        name, observers, "independent", SPP_REFERENCE, 1000, seen_emission=0.0, vertex_strata=False
    )


def _compare(name, observers, control_variate=True, method="multiview", **options):
    """(max |z| over view means, block chi2 per dof, its limit)."""
    ref = _reference(name, observers)
    runs = _runs(name, observers, method, SPP_MULTIVIEW, 0, control_variate, **options)
    views = range(len(observers))
    return compare_views(
        [np.stack([r[v] for r in runs]) for v in views],
        [np.stack([r[v] for r in ref]) for v in views],
        RUNS,
    )


def _assert_unbiased(name, observers, **options):
    z_view, chi2, limit = _compare(name, observers, **options)
    label = Path(name).parent.name if name.endswith(".xml") else name
    print(f"{label} {len(observers)} views {options}: z {z_view:.2f} chi2 {chi2:.2f} < {limit:.2f}")
    assert z_view < 4.5, f"a view mean is off by {z_view:.1f} sigma"
    assert chi2 < limit, f"4x4 block means: chi2/dof {chi2:.2f} >= {limit:.2f}"


#: (scene, rig, resolution) of the cases parametrised on scenes.
SCENE_CASES = [
    *[
        (name, rig, RES)
        for name in ("cornell-box", "cornell-glossy")
        for rig in ("stereo:0.065", "grid:3x3:0.05")
    ],
    TIRE_CASE,
]


@pytest.mark.parametrize("view_patterns", [False, True])
@pytest.mark.parametrize("name, rig, res", SCENE_CASES)
def test_unbiased(name, rig, res, view_patterns):
    """The defaults, and with the shared vertex's view patterns on."""
    _assert_unbiased(name, _rig(name, rig, res), view_patterns=view_patterns)


@pytest.mark.parametrize("name, rig, res", SCENE_CASES)
def test_unbiased_in_stages(name, rig, res):
    """The staged layout (mvpt.integrators.multiview), which rigs of more than
    ``fused_max_members`` observers take; the cases above run fused."""
    _assert_unbiased(name, _rig(name, rig, res), fused_max_members=0)


#: Many views about the target, and off-axis views (principal points shifted).
TARGET_CASES = [
    pytest.param(TIRE, "sphere:32", 8, 64, id="tire-small-sphere:32"),
    pytest.param(TIRE, "sphere:32", 8, 0, id="tire-small-sphere:32-staged"),
    pytest.param("cornell-box", "quilt:8", RES, 64, id="cornell-box-quilt:8"),
]


@pytest.mark.parametrize("name, rig, res, fused_max_members", TARGET_CASES)
def test_unbiased_about_the_target(name, rig, res, fused_max_members):
    """A sphere of views about the tire (the first hit of its camera's centre ray),
    fused and in stages, and a light-field display's quilt of off-axis views."""
    observers = _rig(name, rig, res)
    assert any(o.principal_point for o in observers) == rig.startswith("quilt")
    _assert_unbiased(name, observers, fused_max_members=fused_max_members)


@pytest.mark.parametrize("fused_max_members", [25, 0])
@pytest.mark.parametrize("weights", ["paper", "selected"])
def test_broken_weights_are_detected(weights, fused_max_members):
    """The approximate weights are biased, and the unbiasedness check sees it.

    With the paper's Jacobian roulette on: without any roulette (p_sel = 1 on
    diffuse surfaces) the selected observers are the visible ones and the
    teaching code's sum happens to be the unbiased one.

    Without the weight-sum control variate: the weights are what is tested.
    The control variate corrects each pixel by its weight sum's distance from
    n, which also undoes most of a weight's bias where the radiance is smooth
    (with it on, 'selected' gives chi2/dof 1.36 against a limit of 1.67).  The
    weights' own check is sharper: tests/test_control_variate.py finds both
    approximations off by chi2/dof 23 and 254.
    """
    z_view, chi2, limit = _compare(
        "cornell-box",
        _rig("cornell-box", "grid:3x3:0.05"),
        control_variate=False,
        weights=weights,
        jacobian_selection=True,
        fused_max_members=fused_max_members,
    )
    print(f"broken {weights}: z {z_view:.2f} chi2 {chi2:.2f} (limit {limit:.2f})")
    assert chi2 > limit or z_view > 4.5, f"{weights}: chi2 {chi2:.2f}, z {z_view:.1f} passed"


def test_shared_emission():
    """The emission seen directly estimated by the shared paths, not on its own
    (``seen_emission = 0``): shared with every view that sees it."""
    _assert_unbiased("cornell-box", _rig("cornell-box", "grid:3x3:0.05"), seen_emission=0.0)


def test_seen_emission_with_the_independent_method():
    _assert_unbiased("cornell-box", _rig("cornell-box", "stereo:0.065"), method="independent")


def test_broken_seen_emission_is_detected(monkeypatch):
    """Edge pixels' film points splatted as if each pixel had one: the check fails."""
    from mvpt.integrators import seen_emission

    monkeypatch.setattr(seen_emission, "BROKEN_DENSITY", True)
    z_view, chi2, limit = _compare("cornell-box", _rig("cornell-box", "stereo:0.065"))
    print(f"broken seen emission: z {z_view:.2f} chi2 {chi2:.2f} (limit {limit:.2f})")
    assert chi2 > limit or z_view > 4.5, f"chi2 {chi2:.2f}, z {z_view:.1f} passed"


#: The unshared pixels' extra paths, splatted into the pass's film
#: (mvpt.integrators.unshared): box, gaussian and tent views.
EXTRA_CASES = [
    pytest.param("cornell-glossy", "stereo:0.065", RES, "box", id="cornell-glossy-box"),
    pytest.param("cornell-glossy", "stereo:0.065", RES, "gaussian", id="cornell-glossy-gaussian"),
    pytest.param(TIRE, TIRE_RIG, 24, "tent", id="tire-small-tent"),
    # (Unshared pixels in the edge band: their groups take extra paths whole;
    # the weight-sum check of tests/test_control_variate.py sees a broken twin.)
    pytest.param(TIRE, TIRE_RIG, 24, "gaussian", id="tire-small-gaussian"),
]


def _filtered(name, rig, res, pixel_filter):
    return tuple(replace(o, pixel_filter=pixel_filter) for o in _rig(name, rig, res))


@pytest.mark.parametrize("name, rig, res, pixel_filter", EXTRA_CASES)
def test_unbiased_with_extra_paths(name, rig, res, pixel_filter):
    """Every splat of a pass, the extra paths' included, takes its film
    point's share (checked without the weight-sum control variate, which
    would undo a share off by one factor in a pixel)."""
    observers = _filtered(name, rig, res, pixel_filter)
    settings = RenderSettings(method="multiview", spp=4).validate()
    _, stats = render_job(_scene(name), list(observers), settings)
    assert stats["unshared_paths"]["pixels"] > 0.03 * len(observers) * res * res
    _assert_unbiased(name, observers, control_variate=False)


@pytest.mark.parametrize("pixel_filter", ["box", "gaussian"])
def test_broken_unshared_paths_are_detected(pixel_filter, monkeypatch):
    """The same, the splats not divided by the extra paths' map: the check fails."""
    from mvpt.integrators import unshared

    monkeypatch.setattr(unshared, "BROKEN_COUNTS", True)
    observers = _filtered("cornell-glossy", "stereo:0.065", RES, pixel_filter)
    z_view, chi2, limit = _compare("cornell-glossy", observers, control_variate=False)
    print(f"broken unshared paths: z {z_view:.2f} chi2 {chi2:.2f} (limit {limit:.2f})")
    assert chi2 > limit or z_view > 4.5, f"chi2 {chi2:.2f}, z {z_view:.1f} passed"


def test_broken_view_patterns_are_detected(monkeypatch):
    """The shared vertex's patterns with one fixed shift for every render (each
    render then integrates the light and the bounce with the same points): the
    check fails."""
    from mvpt.integrators import view_patterns

    monkeypatch.setattr(view_patterns, "BROKEN_SHIFT", True)
    rig = _rig("cornell-box", "stereo:0.065")
    z_view, chi2, limit = _compare("cornell-box", rig, view_patterns=True)
    print(f"broken view patterns: z {z_view:.2f} chi2 {chi2:.2f} (limit {limit:.2f})")
    assert chi2 > limit or z_view > 4.5, f"chi2 {chi2:.2f}, z {z_view:.1f} passed"


def test_the_samplers_vertex_samples():
    """The first vertex's samples from the sampler (``vertex_strata = false``)."""
    _assert_unbiased("cornell-glossy", _rig("cornell-glossy", "grid:3x3:0.05"), vertex_strata=False)


def test_broken_vertex_strata_are_detected(monkeypatch):
    """The first vertex's Sobol samples scrambled alike in every pixel and
    render (each render integrates the light and the bounce with the same
    points): the check fails."""
    from mvpt.integrators import sobol

    monkeypatch.setattr(sobol, "BROKEN_SCRAMBLE", True)
    z_view, chi2, limit = _compare("cornell-box", _rig("cornell-box", "stereo:0.065"))
    print(f"broken vertex strata: z {z_view:.2f} chi2 {chi2:.2f} (limit {limit:.2f})")
    assert chi2 > limit or z_view > 4.5, f"chi2 {chi2:.2f}, z {z_view:.1f} passed"


def _behind_the_opening(fused_max_members: int) -> list[np.ndarray]:
    """cornell-box sphere:32 at 24 x 24, 8 spp: the views whose camera is behind
    the plane of the box's open side.  Everything they see is the back of a
    one-sided wall or of the light, black, so their images are exactly 0."""
    scene, (camera,) = builtin_views("cornell-box", "single", 24)
    observers = parse_rig("sphere:32", camera, target=(0.0, 0.0, 0.0))
    settings = RenderSettings(
        method="multiview",
        spp=8,
        seed=1,
        freeze_kernels=False,
        multiview={"fused_max_members": fused_max_members},
    )
    images, _ = render_job(scene, list(observers), settings)
    return [images[o.name] for o in observers if o.origin[2] < 1.0]


@pytest.mark.parametrize("fused_max_members", [25, 0])
def test_no_view_sees_through_the_foot_of_a_wall(fused_max_members):
    """A shared hit next to a wall's foot is not seen from behind the wall: the
    visibility ray ends at the hit (mvpt.sharing.shift.visible)."""
    behind = _behind_the_opening(fused_max_members)
    assert len(behind) == 20
    lit = sum(int(np.count_nonzero(np.asarray(im))) for im in behind)
    assert lit == 0, f"{lit} pixel values above 0 in views that see only black"


def test_a_shortened_visibility_ray_is_detected(monkeypatch):
    """The ray shortened by ShadowEpsilon (as before 2026-12-24): light leaks."""
    from mvpt.sharing import shift

    monkeypatch.setattr(shift, "BROKEN_SHORTENED", True)
    lit = sum(int(np.count_nonzero(np.asarray(im))) for im in _behind_the_opening(25))
    print(f"shortened visibility ray: {lit} pixel values above 0")
    assert lit > 0


def test_sharing_off_is_the_independent_method():
    _assert_unbiased("cornell-glossy", _rig("cornell-glossy", "stereo:0.065"), share=False)


def test_one_observer_rig():
    _assert_unbiased("cornell-glossy", _rig("cornell-glossy", "single"))


@pytest.mark.parametrize("fused_max_members", [25, 0])
def test_jacobian_selection_on(fused_max_members):
    """The paper's roulette on p_jac * p_mat: the O(M^2) denominator on every
    lane, fused and in stages (their roulettes draw different streams).

    (The default, p_sel = 1, shares with every visible candidate: test_unbiased.)
    """
    _assert_unbiased(
        "cornell-glossy",
        _rig("cornell-glossy", "grid:3x3:0.05"),
        jacobian_selection=True,
        material_selection=True,
        fused_max_members=fused_max_members,
    )


@pytest.mark.parametrize("fused_max_members", [25, 0])
def test_sharp_lobes_not_shared(fused_max_members):
    """share_min_alpha 0.2: the floor, the gold box and the copper sphere (alpha
    0.1, 0.1, 0.01) are the independent method's, the large box (0.5) shared."""
    _assert_unbiased(
        "cornell-glossy",
        _rig("cornell-glossy", "stereo:0.065"),
        share_min_alpha=0.2,
        fused_max_members=fused_max_members,
        control_variate=False,  # it would undo much of a weight's error
    )


#: Views 1 apart see the cornell-glossy box's points about 0.25 rad apart:
#: with unshared_alpha 0.2, the floor, the gold box and the copper sphere
#: (conductors of alpha 0.1, 0.1, 0.01, under half that) are too sharp to
#: share, the large box (plastic, 0.5) shared.
WIDE_STEREO = "stereo:1.0"
SHARP = {"unshared_alpha": 0.2, "control_variate": False}


@pytest.mark.parametrize("fused_max_members", [25, 0])
def test_sharp_lobes_left_to_each_view(fused_max_members):
    """Lobes sharper than the angle between the views are not shared
    (MaterialTable.too_sharp_to_share), decided by y alone."""
    rig = _rig("cornell-glossy", WIDE_STEREO)
    _assert_unbiased("cornell-glossy", rig, fused_max_members=fused_max_members, **SHARP)


def test_sharp_lobes_shared():
    """share_sharp_lobes: the same rig with every glossy lobe shared."""
    _assert_unbiased(
        "cornell-glossy", _rig("cornell-glossy", WIDE_STEREO), share_sharp_lobes=True, **SHARP
    )


def test_a_sharp_lobe_choice_by_view_is_detected(monkeypatch):
    """The sharp lobes left unshared only where view 0 traced them (a choice
    that depends on the native view, not on y alone): the check fails."""
    from mvpt.integrators import estimator

    monkeypatch.setattr(estimator, "BROKEN_SHARP", True)
    z_view, chi2, limit = _compare("cornell-glossy", _rig("cornell-glossy", WIDE_STEREO), **SHARP)
    print(f"sharp lobes by view: z {z_view:.2f} chi2 {chi2:.2f} (limit {limit:.2f})")
    assert chi2 > limit or z_view > 4.5, f"chi2 {chi2:.2f}, z {z_view:.1f} passed"


@pytest.mark.parametrize("fused_max_members", [25, 0])
def test_material_selection_on(fused_max_members):
    """The roulette on p_mat alone: the O(M^2) denominator on the glossy lanes."""
    _assert_unbiased(
        "cornell-glossy",
        _rig("cornell-glossy", "stereo:0.065"),
        material_selection=True,
        fused_max_members=fused_max_members,
    )


def test_unbiased_on_a_sphere_rig_with_the_view_table():
    """The staged layout with its view table (mvpt.sharing.cull) on a sphere of
    views around a closed object, where the table leaves out a third or more
    of the pairs before the cheap tests."""
    observers = closed_sphere()
    settings = RenderSettings(method="multiview", spp=2, multiview={"fused_max_members": 0})
    _, stats = render_job(_scene(CLOSED), observers, settings)
    pairs = stats["candidate_shifts"] + stats["shareable_paths"]
    assert stats["culled_shifts"] > 0.3 * pairs
    assert stats["passed_cheap_tests"] < stats["candidate_shifts"] - stats["culled_shifts"]
    # Without the weight-sum control variate (the default of static renders):
    # it would undo much of a weight's error (test_broken_weights_are_detected).
    _assert_unbiased(CLOSED, observers, control_variate=False, fused_max_members=0)


def test_a_broken_view_table_is_detected(monkeypatch):
    """A table that leaves out views that see y (every third observer, from
    every list): their terms are missing from the other views' denominators,
    and they get no shared samples.  The unbiasedness check must see it."""
    from mvpt.sharing import cull

    table = cull.visible_table

    def without_some_views(*args):
        keep = table(*args)
        keep[:, ::3] = False
        return keep

    monkeypatch.setattr(cull, "visible_table", without_some_views)
    z_view, chi2, limit = _compare(
        CLOSED, closed_sphere(), control_variate=False, fused_max_members=0
    )
    print(f"broken view table: z {z_view:.2f} chi2 {chi2:.2f} (limit {limit:.2f})")
    assert chi2 > limit or z_view > 4.5, f"chi2 {chi2:.2f}, z {z_view:.1f} passed"


def test_thin_lenses_with_different_radii():
    base = replace(get_builtin("cornell-box").camera, width=RES, height=RES)
    observers = (
        replace(base, name="pinhole"),
        replace(
            base,
            name="lens-small",
            origin=(0.05, 0, 3.9),
            target=(0.05, 0, 0),
            aperture_radius=0.02,
            focus_distance=3.9,
        ),
        replace(
            base,
            name="lens-large",
            origin=(-0.05, 0.03, 3.9),
            target=(-0.05, 0.03, 0),
            aperture_radius=0.08,
            focus_distance=3.0,
        ),
    )
    _assert_unbiased("cornell-box", observers)


def test_observers_of_different_resolutions_and_fovs():
    base = get_builtin("cornell-glossy").camera
    observers = (
        replace(base, name="square", width=32, height=32),
        replace(
            base,
            name="tall",
            origin=(0.06, 0, 3.9),
            target=(0.06, 0, 0),
            width=24,
            height=40,
            fov=50,
        ),
        replace(
            base,
            name="wide",
            origin=(-0.06, 0, 3.9),
            target=(-0.06, 0, 0),
            width=40,
            height=24,
            fov=30,
        ),
    )
    _assert_unbiased("cornell-glossy", observers)


def _wall_in_front_of_a_camera() -> tuple[mi.Scene, list[Observer]]:
    """A stereo pair 6 units from a lit back wall; a small panel 3 mm past the
    right camera's near plane fills its view.  (A shadow ray shortened by
    Mitsuba's relative ShadowEpsilon at the camera end, 6 x 9e-4 = 5 mm, misses
    the panel.)"""
    scene = mi.load_dict(
        {
            "type": "scene",
            "sky": {"type": "constant", "radiance": {"type": "rgb", "value": 0.5}},
            "back": {
                "type": "rectangle",
                "to_world": mi.ScalarTransform4f().scale(4.0),
                "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.8}},
            },
            "lamp": {
                "type": "sphere",
                "center": [0.5, 1.0, 2.0],
                "radius": 0.3,
                "emitter": {"type": "area", "radiance": {"type": "rgb", "value": 10.0}},
            },
            "panel": {
                "type": "rectangle",
                "to_world": mi.ScalarTransform4f().translate([0.5, 0, 6 - 0.013])
                @ mi.ScalarTransform4f().scale(0.05),
                "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.2}},
            },
        }
    )
    cams = [
        Observer(name=n, origin=(x, 0, 6), target=(x, 0, 0), fov=40, width=16, height=16)
        for n, x in (("left", -0.5), ("right", 0.5))
    ]
    return scene, cams


@pytest.mark.parametrize("broken", [False, True], ids=["visibility", "shortened-at-camera"])
def test_a_wall_just_in_front_of_a_camera(monkeypatch, broken):
    """The connection to a camera is blocked by a surface a few mm past its near
    plane, as its own camera rays are: the right view's mean agrees with the
    independent method's.  The twin (the shadow ray from the vertex to the near
    plane, shortened at the camera end) sees the wall through the panel."""
    import mvpt.integrators.estimator as estimator

    if broken:

        def shortened(scene, shift, active):
            return ~scene.ray_test(shift.si.spawn_ray_to(shift.near_point), active)

        monkeypatch.setattr(estimator, "visible", shortened)
    scene, cams = _wall_in_front_of_a_camera()
    means = {}
    for method, spp in (("independent", 32), ("multiview", 16)):
        runs = []
        for r in range(RUNS):
            settings = RenderSettings(method=method, spp=spp, seed=40 + r)
            images, stats = render_job(scene, cams, settings)
            runs.append([images[o.name].mean() for o in cams])
        means[method] = np.array(runs)
    z = np.abs(zscores(means["multiview"], means["independent"]))
    print(f"view z scores {z}, {stats['contributions_per_path']:.2f} contributions per path")
    if broken:  # the left view's paths reach the right camera through the panel
        assert stats["contributions_per_path"] > 1.2
        assert z.max() > 6
    else:  # nothing is shared: each camera sees what the other cannot
        assert stats["contributions_per_path"] < 1.001
        assert z.max() < 4.5


def _panels_from_behind() -> mi.Scene:
    """Two twosided diffuse panels whose normals face away from the cameras
    (seen from the back), one one-sided diffuse panel facing them, under a
    constant sky and a small area light."""
    flip = mi.ScalarTransform4f().rotate([1, 0, 0], 180)
    return mi.load_dict(
        {
            "type": "scene",
            "sky": {"type": "constant", "radiance": {"type": "rgb", "value": 0.3}},
            "lamp": {
                "type": "sphere",
                "center": [0.6, 0.8, 1.5],
                "radius": 0.2,
                "emitter": {"type": "area", "radiance": {"type": "rgb", "value": 8.0}},
            },
            "back": {
                "type": "rectangle",
                "to_world": flip @ mi.ScalarTransform4f().scale(0.8),
                "bsdf": {"type": "twosided", "bsdf": {"type": "diffuse"}},
            },
            "tilted": {
                "type": "rectangle",
                "to_world": mi.ScalarTransform4f().translate([0.3, -0.3, 0.4])
                @ mi.ScalarTransform4f().rotate([1, 1, 0], 120)
                @ mi.ScalarTransform4f().scale(0.3),
                "bsdf": {
                    "type": "twosided",
                    "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.7}},
                },
            },
            "front": {
                "type": "rectangle",
                "to_world": mi.ScalarTransform4f().translate([-0.4, 0.4, 0.3])
                @ mi.ScalarTransform4f().scale(0.25),
                "bsdf": {"type": "diffuse"},
            },
        }
    )


@pytest.mark.parametrize("scene_name", ["cornell-glossy", "panels-from-behind"])
def test_view_free_lobes_equal_their_full_evaluation(monkeypatch, scene_name):
    """Diffuse members are evaluated once per prefix
    (mvpt.integrators.estimator.SharedVertex), twosided ones from the side the
    native view sees; evaluating every member's lobe instead gives the same
    image."""
    import mvpt.sharing.materials as materials

    if scene_name == "panels-from-behind":
        scene = _panels_from_behind()
        base = Observer(
            name="cam", origin=(0, 0, 3), target=(0, 0, 0), fov=40, width=RES, height=RES
        )
        observers = parse_rig("grid:3x3:0.1", base)
    else:
        scene, observers = _scene(scene_name), list(_rig(scene_name, "grid:3x3:0.05"))
    settings = RenderSettings(method="multiview", spp=4, seed=5, sampler="multijitter")
    images, stats = render_job(scene, observers, settings)
    assert stats["contributions_per_path"] > 4  # the paths are shared
    monkeypatch.setattr(materials, "_VIEW_FREE_PLUGINS", set())
    full, _ = render_job(scene, observers, settings)
    for o in observers:
        np.testing.assert_allclose(images[o.name], full[o.name], rtol=1e-4, atol=1e-6)
        assert images[o.name].mean() > 0
