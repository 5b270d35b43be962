"""AOVs: the first hit of the camera rays (mvpt.integrators.aovs), their EXR
channels and the RGBA views (mvpt.io.aovs).

The references are analytic and computed here in NumPy from the observer's
look-at frame and field of view (not through mvpt.camera): a plane's depth,
a sphere's normals and silhouette, a diffuse plane's albedo.
"""

import math
from dataclasses import replace

import drjit as dr
import mitsuba as mi
import numpy as np
import OpenEXR
import pytest
from PIL import Image

import mvpt
from mvpt.camera import CameraArray
from mvpt.errors import MvptError
from mvpt.integrators import render_job
from mvpt.integrators.aovs import first_hit, render_aovs
from mvpt.integrators.sobol import VertexSamples
from mvpt.job import RenderSettings
from mvpt.observers import Observer
from mvpt.scene.animation import Animation, Keyframe, Track

ALL = ("depth", "normal", "albedo", "alpha")
T = mi.ScalarTransform4f
REFLECTANCE = (0.2, 0.5, 0.7)


def _rgb(*value):
    return {"type": "rgb", "value": list(value)}


def _plane_scene(bsdf=None, sky: float | None = None):
    """A large square in the plane z = 0 facing +z (diffuse REFLECTANCE by default)."""
    bsdf = bsdf or {"type": "diffuse", "reflectance": {"type": "rgb", "value": REFLECTANCE}}
    scene = {
        "type": "scene",
        "plane": {"type": "rectangle", "to_world": T().scale(50), "bsdf": bsdf},
    }
    if sky is not None:
        scene["sky"] = {"type": "constant", "radiance": {"type": "rgb", "value": sky}}
    return mi.load_dict(scene)


def _sphere_scene(radius: float, sky: float | None = None):
    scene = {
        "type": "scene",
        "ball": {
            "type": "sphere",
            "radius": radius,
            "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.5}},
        },
    }
    if sky is not None:
        scene["sky"] = {"type": "constant", "radiance": {"type": "rgb", "value": sky}}
    return mi.load_dict(scene)


def _aovs(scene, observers, spp=16, channels=ALL, background=False, seed=0):
    cameras = CameraArray(observers)
    return render_aovs(scene, cameras, channels, spp, seed, 1 << 20, background=background)[0]


def _film_plane(obs: Observer, fx: np.ndarray, fy: np.ndarray):
    """(a, b) on the plane z = 1 of the camera frame (x left, y up) of film points
    (pixels): a = (1 - 2 fx / W) tan(fov_x / 2), b = (1 - 2 fy / H) tan(fov_x / 2) H / W."""
    t = math.tan(math.radians(obs.fov) / 2)
    return (1 - 2 * fx / obs.width) * t, (1 - 2 * fy / obs.height) * t * obs.height / obs.width


def _pixel_centres(obs: Observer):
    fy, fx = np.meshgrid(
        np.arange(obs.height) + 0.5, np.arange(obs.width) + 0.5, indexing="ij"
    )  # (H, W)
    return fx, fy


def _first_hit_at(scene, obs: Observer, fx: np.ndarray, fy: np.ndarray) -> dict:
    """first_hit through the given film points (lens centre, time 0), as NumPy."""
    cameras = CameraArray([obs])
    n = fx.size
    k = dr.zeros(mi.UInt32, n)
    film = mi.Point2f(
        mi.Float(fx.ravel().astype(np.float32)), mi.Float(fy.ravel().astype(np.float32))
    )
    half = mi.Point2f(dr.full(mi.Float, 0.5, n), dr.full(mi.Float, 0.5, n))
    vertex = VertexSamples(half, half, dr.full(mi.Float, 0.5, n), dr.full(mi.Float, 0.5, n))
    h = first_hit(
        scene, cameras, k, film, half, dr.zeros(mi.Float, n), vertex, dr.arange(mi.UInt32, n)
    )
    out = {"hit": np.array(h.hit), "depth": np.array(h.depth), "distance": np.array(h.distance)}
    out["normal"] = np.array(h.normal).T
    out["albedo"] = np.array(h.albedo).T
    return {key: v.reshape(*fx.shape, *v.shape[1:]) for key, v in out.items()}


def _camera_frame(obs: Observer):
    """(right, up, backward): the OpenGL camera axes in world space."""
    right, up, forward = obs.basis()
    return right, up, -forward


def _rays(obs: Observer, fx: np.ndarray, fy: np.ndarray) -> np.ndarray:
    """Unit world directions of pinhole rays through film points (..., 3)."""
    right, up, forward = obs.basis()
    a, b = _film_plane(obs, fx, fy)
    d = forward + a[..., None] * -right + b[..., None] * up
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


# -- depth -------------------------------------------------------------------

DISTANCE = 3.0


def _plane_observer(**kw) -> Observer:
    return Observer(
        name="cam", origin=(0.0, 0.0, DISTANCE), target=(0.0, 0.0, 0.0), fov=50.0,
        width=24, height=16, **kw,
    )  # fmt: skip


def test_depth_of_a_plane_at_pixel_centres():
    """A plane DISTANCE in front of the camera, square to its axis: Z is DISTANCE
    at every pixel centre and the ray distance DISTANCE |(a, b, 1)|, to float precision."""
    obs = _plane_observer()
    fx, fy = _pixel_centres(obs)
    h = _first_hit_at(_plane_scene(), obs, fx, fy)
    assert h["hit"].all()
    np.testing.assert_allclose(h["depth"], DISTANCE, rtol=1e-6)
    a, b = _film_plane(obs, fx, fy)
    np.testing.assert_allclose(h["distance"], DISTANCE * np.sqrt(1 + a**2 + b**2), rtol=2e-6)


@pytest.mark.parametrize("lens", [False, True], ids=["pinhole", "thinlens"])
def test_depth_of_a_plane_over_the_pixels(lens):
    """The pass's per-pixel means: Z exactly DISTANCE (every sample's, a thin
    lens's too).  Pinhole: the ray distance f = DISTANCE |(a, b, 1)| at the
    pixel's 16 film points, a (0, 4, 2)-net (one point in each 1/16 of either
    axis), whose mean is within (|df/dx| + |df/dy|) / 32 of f at the centre,
    plus f's curvature over the pixel, DISTANCE (da^2 + db^2) / 24."""
    kw = {"aperture_radius": 0.1, "focus_distance": 2.0} if lens else {}
    obs = _plane_observer(**kw)
    aov = _aovs(_plane_scene(), [obs])["cam"]
    np.testing.assert_allclose(aov["alpha"], 1.0, rtol=0, atol=0)
    np.testing.assert_allclose(aov["depth"], DISTANCE, rtol=2e-6)
    if not lens:

        def f(fx, fy):
            a, b = _film_plane(obs, fx, fy)
            return DISTANCE * np.sqrt(1 + a**2 + b**2)

        fx, fy = _pixel_centres(obs)
        gx = np.abs(f(fx + 0.5, fy) - f(fx - 0.5, fy))
        gy = np.abs(f(fx, fy + 0.5) - f(fx, fy - 0.5))
        da, db = (2 * d for d in _film_plane(obs, 0.0, 0.0))  # (a, b) at x = 0 are half a film
        curvature = DISTANCE * ((da / obs.width) ** 2 + (db / obs.height) ** 2) / 24
        error = np.abs(aov["distance"] - f(fx, fy))
        assert (error <= (gx + gy) / 32 + curvature + 2e-6 * DISTANCE).all(), error.max()
    else:  # rays from points on the lens: longer than the axis distance
        assert (aov["distance"] > DISTANCE).all()


@pytest.mark.parametrize(("pixel_filter", "sample_border"), [("tent", True), ("gaussian", False)])
def test_wide_filters_keep_constant_channels_exact(pixel_filter, sample_border):
    """Tent and gaussian observers splat into the pixels within their radius with
    weights 1 / cover(x); the means divide by the pixels' weight sums, so a full
    view stays exactly covered (without sample_border too)."""
    obs = _plane_observer(pixel_filter=pixel_filter, sample_border=sample_border)
    aov = _aovs(_plane_scene(), [obs])["cam"]
    np.testing.assert_allclose(aov["alpha"], 1.0, rtol=1e-6)
    np.testing.assert_allclose(aov["depth"], DISTANCE, rtol=2e-6)
    np.testing.assert_allclose(aov["albedo"], np.broadcast_to(REFLECTANCE, (16, 24, 3)), rtol=1e-5)


# -- normals and silhouette of a sphere ----------------------------------------

RADIUS = 1.0


def _sphere_observer(res=48) -> Observer:
    """Off the axes (the camera frame is not the world's): 4.3 units from the centre."""
    return Observer(
        name="cam", origin=(2.5, 1.5, 3.2), target=(0.0, 0.0, 0.0), fov=40.0,
        width=res, height=res,
    )  # fmt: skip


def _sphere_hits(obs: Observer, fx, fy):
    """(hit, world point) of pinhole rays through film points on the unit sphere."""
    o = np.asarray(obs.origin)
    d = _rays(obs, fx, fy)
    b = d @ o
    disc = b * b - (o @ o - RADIUS**2)
    t = -b - np.sqrt(np.maximum(disc, 0))
    return disc > 0, o + t[..., None] * d


def test_normals_of_a_sphere_in_camera_space():
    """Pixels inside the silhouette: the mean of the analytic normals over an 8 x 8
    grid in the pixel, in the OpenGL camera frame (x right, y up, z backward)."""
    obs = _sphere_observer()
    aov = _aovs(_sphere_scene(RADIUS), [obs], spp=64)["cam"]
    g = (np.arange(8) + 0.5) / 8
    fy, fx = np.meshgrid(
        (np.arange(obs.height)[:, None] + g).ravel(),
        (np.arange(obs.width)[:, None] + g).ravel(),
        indexing="ij",
    )
    hit, p = _sphere_hits(obs, fx, fy)
    n = p / RADIUS  # outward
    right, up, back = _camera_frame(obs)
    n_cam = np.stack([n @ right, n @ up, n @ back], axis=-1) * hit[..., None]
    expected = n_cam.reshape(obs.height, 8, obs.width, 8, 3).mean(axis=(1, 3))
    inside = hit.reshape(obs.height, 8, obs.width, 8).all(axis=(1, 3))
    assert inside.sum() > 300
    np.testing.assert_allclose(aov["normal"][inside], expected[inside], atol=0.01)
    # The convention: facing the camera (+z), right of centre +x, above it +y.
    c = obs.width // 2
    assert (aov["normal"][inside][:, 2] > 0).all()
    assert aov["normal"][c, c + 8, 0] > 0.2 and aov["normal"][c - 8, c, 1] > 0.2


def test_normals_at_pixel_centres_are_the_analytic_ones():
    obs = _sphere_observer()
    fx, fy = _pixel_centres(obs)
    h = _first_hit_at(_sphere_scene(RADIUS), obs, fx, fy)
    hit, p = _sphere_hits(obs, fx, fy)
    assert (h["hit"] == hit).mean() > 0.995  # (rays grazing the silhouette may differ)
    both = h["hit"] & hit
    right, up, back = _camera_frame(obs)
    n = p / RADIUS
    n_cam = np.stack([n @ right, n @ up, n @ back], axis=-1)
    np.testing.assert_allclose(h["normal"][both], n_cam[both], atol=2e-3)
    np.testing.assert_allclose(h["depth"][both], (p - obs.origin)[both] @ -back, rtol=1e-5)


def test_alpha_at_a_silhouette():
    """A sphere on the axis, a sky behind it (background, not geometry): alpha 1
    in pixels inside its disc on the film, 0 in those outside, and the sum of the
    fractional edge pixels the disc's area, r = R / sqrt(D^2 - R^2) on the plane z = 1."""
    D, res, fov = 4.0, 64, 40.0
    obs = Observer(name="cam", origin=(0, 0, D), target=(0, 0, 0), fov=fov, width=res, height=res)
    aov = _aovs(_sphere_scene(RADIUS, sky=0.5), [obs], channels=("alpha",))["cam"]["alpha"]
    t = math.tan(math.radians(fov) / 2)
    r_px = RADIUS / math.sqrt(D * D - RADIUS * RADIUS) * res / (2 * t)  # radius in pixels
    # Nearest and farthest point of each pixel from the film centre.
    edges = np.arange(res + 1) - res / 2
    lo = np.minimum(np.abs(edges[:-1]), np.abs(edges[1:])) * (
        np.sign(edges[:-1]) == np.sign(edges[1:])
    )
    hi = np.maximum(np.abs(edges[:-1]), np.abs(edges[1:]))
    near = np.hypot(lo[:, None], lo[None, :])
    far = np.hypot(hi[:, None], hi[None, :])
    inside, outside = far < r_px, near > r_px
    assert inside.sum() > 200 and (~inside & ~outside).sum() > 50
    assert (aov[inside] == 1).all() and (aov[outside] == 0).all()
    edge = aov[~inside & ~outside]
    assert ((edge > 0) & (edge < 1)).mean() > 0.8
    area = math.pi * r_px**2
    assert abs(aov.sum() - area) < 0.003 * area, (aov.sum(), area)


# -- albedo ------------------------------------------------------------------


def test_albedo_of_a_diffuse_plane_is_its_reflectance():
    aov = _aovs(_plane_scene(), [_plane_observer()])["cam"]
    np.testing.assert_allclose(
        aov["albedo"], np.broadcast_to(REFLECTANCE, aov["albedo"].shape), rtol=1e-6
    )


@pytest.mark.parametrize(
    "bsdf, expected",
    [
        ({"type": "dielectric"}, 1.0),
        ({"type": "thindielectric"}, None),
        ({"type": "conductor"}, 1.0),
    ],
    ids=["dielectric", "thindielectric", "mirror"],
)
def test_albedo_at_delta_lobes(bsdf, expected):
    """Smooth glass: 1 (reflected or refracted, importance transport); a perfect
    mirror: its reflectance, 1.  A thin dielectric's transmission is a null
    interaction: those rays go through to the sky (background), so alpha is the
    Fresnel reflectance's share and albedo (premultiplied) equals alpha."""
    aov = _aovs(_plane_scene(bsdf, sky=1.0), [_plane_observer()])["cam"]
    if expected is not None:
        np.testing.assert_allclose(aov["albedo"], expected, rtol=1e-6)
        np.testing.assert_allclose(aov["alpha"], 1.0)
    else:
        assert 0 < aov["alpha"].mean() < 0.3
        np.testing.assert_allclose(aov["albedo"], aov["alpha"][..., None].repeat(3, -1), atol=1e-6)


def test_glossy_albedo_is_smooth_and_the_directional_albedo():
    """A rough plastic plane (a diffuse and a specular lobe): the BSDF samples
    are the same points in every pixel, so the albedo has no pixel-to-pixel
    noise (its Laplacian is ~0; independent samples in each pixel leave up to
    3e-2); at the centre pixel (seen head-on) it is rho(w_i) of 65536
    independent BSDF samples, within 1.5 %."""
    bsdf = {"type": "roughplastic", "alpha": 0.2, "diffuse_reflectance": _rgb(0.2, 0.4, 0.6)}
    obs = replace(_plane_observer(), width=32, height=32)
    albedo = _aovs(_plane_scene(bsdf), [obs])["cam"]["albedo"]
    lap = albedo[1:-1, 1:-1] - 0.25 * (
        albedo[:-2, 1:-1] + albedo[2:, 1:-1] + albedo[1:-1, :-2] + albedo[1:-1, 2:]
    )
    assert np.abs(lap).max() < 2e-3
    n = 1 << 16
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi, si.sh_frame = mi.Vector3f(0, 0, 1), mi.Frame3f(mi.Vector3f(0, 0, 1))
    rng = mi.PCG32(n)
    u1, u2 = rng.next_float32(), mi.Point2f(rng.next_float32(), rng.next_float32())
    _, w = mi.load_dict(bsdf).sample(mi.BSDFContext(mi.TransportMode.Importance), si, u1, u2)
    rho = np.array(w).mean(axis=1)
    np.testing.assert_allclose(albedo[16, 16], rho, rtol=0.015)


# -- motion: mid-shutter ---------------------------------------------------------


def test_motion_takes_the_first_hit_at_mid_shutter():
    """A quad sliding x = -0.5 + t: frames open over [0, 0.5] and [0.5, 1] see
    it at t = 0.25 and 0.75 (its centre at -0.25 and 0.25); the geometry is
    back as loaded afterwards."""
    half = 0.25
    scene = mi.load_dict({
        "type": "scene",
        "quad": {"type": "cube", "to_world": T().translate([-0.5, 0, 0]).scale([half, half, 1e-3])},
    })  # fmt: skip
    anim = Animation(tracks=(Track("quad", (Keyframe(0.0), Keyframe(1.0, translate=(1, 0, 0)))),))
    base = Observer(name="f0", origin=(0, 0, 3), target=(0, 0, 0), fov=45, width=48, height=8)
    observers = [replace(base, t0=0.0, t1=0.5), replace(base, name="f1", t0=0.5, t1=1.0)]
    settings = RenderSettings(method="independent", spp=1, aov="alpha")
    _, stats = render_job(scene, observers, settings, animation=anim)
    t = math.tan(math.radians(45) / 2)
    for name, centre in (("f0", -0.25), ("f1", 0.25)):
        alpha = stats["_aovs"][name]["alpha"].mean(axis=0)
        fx = np.arange(48) + 0.5
        x = -(1 - 2 * fx / 48) * t * (3 - 1e-3)  # world x on the quad's front (x right)
        covered = np.abs(x - centre) < half - 0.05
        clear = np.abs(x - centre) > half + 0.05
        assert (alpha[covered] == 1).all() and (alpha[clear] == 0).all(), name
    assert stats["aov"]["time"] == "mid-shutter"


# -- outputs and the render itself --------------------------------------------------


def _job(tmp_path, **render):
    job = mvpt.Job(scene="cornell-box", rig="stereo:0.065", resolution=(24, 16), out=str(tmp_path))
    job.settings = RenderSettings(spp=4, quiet=True, **render)
    return job


@pytest.mark.parametrize("method", ["independent", "multiview"])
def test_the_image_is_the_same_with_aovs(tmp_path, method):
    """The AOV pass comes after the render's passes and uses none of their
    random numbers or films: the independent method's image is bitwise the
    same; the multi-view method's within the order of its parallel atomic
    splats, which differs from run to run anyway (an ulp or two, as in
    test_golden).  The AOVs do not depend on the method."""
    plain = mvpt.render(_job(tmp_path, method=method))
    with_aovs = mvpt.render(
        _job(tmp_path, method=method, aov="depth,normal,albedo,alpha", rgba=True)
    )
    assert plain.aovs is None
    for name, image in plain.images.items():
        if method == "independent":
            assert np.array_equal(image, with_aovs.images[name]), name
        else:
            np.testing.assert_allclose(with_aovs.images[name], image, rtol=1e-6, atol=1e-7)
    other = mvpt.render(_job(tmp_path, method="independent", aov="depth,normal,albedo,alpha"))
    for name, aov in other.aovs.items():
        for channel, value in aov.items():
            np.testing.assert_array_equal(value, with_aovs.aovs[name][channel])


def test_exr_channels_read_back_with_openexr(tmp_path):
    job = _job(tmp_path, aov="depth,normal,albedo,alpha")
    result = mvpt.render(job)
    result.save(tmp_path)
    with OpenEXR.File(str(tmp_path / "views" / "cam-left.exr"), separate_channels=True) as f:
        ch = {name: np.asarray(c.pixels) for name, c in f.channels().items()}
    expected = {"R", "G", "B", "depth.Z", "depth.ray", "alpha.A"}
    expected |= {f"normal.{c}" for c in "XYZ"} | {f"albedo.{c}" for c in "RGB"}
    assert set(ch) == expected
    aov = result.aovs["cam-left"]
    np.testing.assert_array_equal(ch["depth.Z"], aov["depth"])
    np.testing.assert_array_equal(ch["depth.ray"], aov["distance"])
    np.testing.assert_array_equal(ch["normal.Y"], aov["normal"][..., 1])
    np.testing.assert_array_equal(ch["albedo.R"], aov["albedo"][..., 0])
    np.testing.assert_array_equal(ch["R"], result.images["cam-left"][..., 0])
    assert result.stats["aov"]["channels"] == list(ALL)


def test_rgba_views_have_a_transparent_background(tmp_path):
    """A sphere in front of a sky: the PNG is RGBA with alpha 0 in the corners and
    255 in the middle; the EXR's A is the coverage and its colour is 0 where A is."""
    obs = Observer(name="cam", origin=(0, 0, 4), target=(0, 0, 0), fov=40, width=32, height=32)
    scene = _sphere_scene(RADIUS, sky=0.8)
    settings = RenderSettings(method="independent", spp=4, rgba=True)
    images, stats = render_job(scene, [obs], settings)
    result = mvpt.api.RenderResult([obs], images, stats, aovs=stats.pop("_aovs"), rgba=True)
    result.save(tmp_path)
    png = Image.open(tmp_path / "views" / "cam.png")
    assert png.mode == "RGBA"
    px = np.asarray(png)
    assert (px[0, 0] == 0).all() and px[16, 16, 3] == 255
    with OpenEXR.File(str(tmp_path / "views" / "cam.exr"), separate_channels=True) as f:
        ch = {name: np.asarray(c.pixels) for name, c in f.channels().items()}
    assert {"R", "G", "B", "A"} <= set(ch) and "alpha.A" not in ch
    alpha = result.aovs["cam"]["alpha"]
    np.testing.assert_array_equal(ch["A"], alpha)
    assert (ch["R"][alpha == 0] == 0).all() and images["cam"][0, 0, 0] == pytest.approx(0.8)
    # Inside the disc no sky is seen directly: the colour is the render's.
    full = alpha == 1
    np.testing.assert_array_equal(ch["G"][full], images["cam"][..., 1][full])


def test_unknown_aov_names_are_refused():
    with pytest.raises(MvptError, match="did you mean 'normal'") as e:
        RenderSettings(aov="depth,normals").validate()
    assert e.value.key == "aov"
    assert RenderSettings(aov=" Alpha, depth ").aov_names() == ("depth", "alpha")
    assert RenderSettings(rgba=True).aov_names() == ("alpha",)


def test_cli_writes_aov_channels_and_rgba(tmp_path):
    from typer.testing import CliRunner

    from mvpt.cli import app

    out = tmp_path / "out"
    args = ["render", "--scene", "cornell-box", "--resolution", "16x12", "--spp", "2", "-q"]
    args += ["--aov", "depth,normal", "--rgba", "--aov-spp", "4", "--out", str(out)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    view = next((out / "views").glob("*.exr"))
    with OpenEXR.File(str(view), separate_channels=True) as f:
        names = set(f.channels())
    assert names == {"R", "G", "B", "A", "depth.Z", "depth.ray", "normal.X", "normal.Y", "normal.Z"}
    assert Image.open(view.with_suffix(".png")).mode == "RGBA"
    stats = mvpt.io.read_stats(out / "stats.json")
    assert stats["aov"]["spp"] == 4 and stats["aov"]["channels"] == ["depth", "normal", "alpha"]
