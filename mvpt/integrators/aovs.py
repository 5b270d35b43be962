"""AOVs: what each view's camera rays hit first, in a pass of their own.

Per view and pixel, from the first surface the view's camera rays meet
(:meth:`~mvpt.camera.CameraArray.sample_ray`, the rays the render traces,
native sample layout of :func:`~mvpt.integrators.wavefront.native_samples`):

=============  ============================================================
``alpha``      coverage: the pixel's share of rays that hit a surface (an
               environment emitter seen, or nothing, is background)
``depth``      distance of the hit along the optical axis, z = (p - o) . f
               (o the camera's centre, f its forward axis): Z-depth
``distance``   distance along the ray, |p - L| (L the ray's lens point)
``normal``     the shading normal in the camera's frame, OpenGL convention
               as Blender and NeRF tools use: x right, y up, z backward
               (towards the viewer: a surface facing the camera has z > 0);
               as Mitsuba orients it (not flipped towards the ray)
``albedo``     the directional albedo rho(w_i) = int f(w_i, w_o) cos dw_o of
               the BSDF there, clamped to [0, 1] (what Open Image Denoise
               takes; below)
=============  ============================================================

One more channel, for the denoiser (mvpt.denoise) and not written to files:
``emitter``, the pixel's share of rays that see emission directly (a light's
surface or the environment), where the render has no path noise.

``--aov depth`` gives both depth channels.  Each pixel is the weighted mean of
its ``n`` samples, the weights those of the render's film (1 for the box filter;
tent and gaussian observers splat into the pixels within the filter's radius
with weight 1 / cover(x),
:meth:`~mvpt.film.Film.splat`), divided by the pixel's weight sum C:

    alpha = sum_i w_i h_i / C,      normal = sum_i w_i h_i n_i / C,
    albedo = sum_i w_i h_i rho_i / C,
    depth = sum_i w_i h_i z_i / sum_i w_i h_i   (0 where no sample hits)

with h_i = 1 where sample i hits a surface.  Normal and albedo are thus
premultiplied by alpha (0 on the background, as an RGBA EXR's colour is and
as Open Image Denoise expects features to be filtered like the colour);
depth is the mean over the hits (0 marks "no surface", as nerfstudio's
depth losses read it).  Sample i of a pixel takes its film and lens points
from point i of the pixel's own Sobol sequence (scrambled per pixel, as the
render's film points are), so edges are antialiased by a stratified
pattern; there is no path-tracing noise.

Albedo: one BSDF sample per AOV sample, its weight f cos / pdf, in
importance transport mode (no 1 / eta^2 on refraction).  The BSDF samples
are the same n points in every pixel (sample i takes point i of one
sequence scrambled once per render), so a pixel's albedo is a fixed n-point
quadrature of rho(w_i): a smooth function of the surface and the view, with
no noise from pixel to pixel.  It is exact where the weight does not depend
on the sample: diffuse surfaces (their reflectance), a smooth mirror or
metal (its Fresnel reflectance F(theta)), a clear smooth dielectric
(exactly 1, reflected or refracted): Open Image Denoise's recommendations
for delta lobes (albedo 1 for dielectrics, the reflectivity for metals).
Glossy and layered BSDFs get their directional albedo to the quadrature's
accuracy (about 1 % at n = 16 on a GGX lobe).

Null interactions (``mask`` with opacity < 1, ``null``, a thin dielectric's
straight transmission) are passed through, as the paths pass them: a leaf
masked away shows what is behind it, and a fully masked pixel is background.

Motion: each observer's AOVs are taken at the middle of its shutter, with the
animation posed there (one pose per distinct mid-shutter time), not at the
render's time samples; a moving object is sharp where it is at mid-shutter.

The pass runs once per render, after its passes (``Renderer`` films and
random numbers untouched: the image is the same with or without it), over
all observers in one kernel per chunk.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np

from ..camera import CameraArray
from ..film import Film
from ..observers import Observer
from .sobol import VertexSamples, vertex_samples
from .wavefront import chunk_seed, chunks, make_sampler, native_samples

#: Chunk index of the per-render seed of the pass's sequences (film and lens
#: points per pixel; then, one for all pixels, the albedo's BSDF samples).
SEQUENCE_SEED = 0xA0F5
#: Null interactions passed through before a ray counts as stopped there.
MAX_NULL_CROSSINGS = 8


@dataclass
class FirstHit:
    """Per lane: what the camera ray meets first (see the module's table)."""

    hit: mi.Bool
    depth: mi.Float
    distance: mi.Float
    normal: mi.Vector3f
    albedo: mi.Color3f
    #: The emission of the environment seen where nothing is hit (0 elsewhere).
    background: mi.Color3f
    #: 1 where the ray sees emission directly (a light's surface, the environment).
    emitter: mi.Float


@dr.syntax
def first_hit(
    scene: mi.Scene,
    cameras: CameraArray,
    k: mi.UInt32,
    film: mi.Point2f,
    lens_u: mi.Point2f,
    time: mi.Float,
    vertex: VertexSamples,
    key: mi.UInt32,
) -> FirstHit:
    """The first hit of observer k's ray through ``film`` (pixels) and lens sample
    ``lens_u`` at ``time``; ``vertex`` gives the BSDF sample (bounce, lobe) of the
    albedo, a TEA hash of ``key`` (one per lane) the samples after null crossings."""
    ray = cameras.sample_ray(k, film, lens_u)
    ray.time = mi.Float(time)  # (sample_ray takes one time for all lanes)
    ctx = mi.BSDFContext(mi.TransportMode.Importance)
    si = scene.ray_intersect(ray, mi.RayFlags.All, coherent=True)
    bs, weight = si.bsdf().sample(ctx, si, vertex.lobe, vertex.bounce, si.is_valid())
    crossings = mi.UInt32(0)
    through = si.is_valid() & mi.has_flag(bs.sampled_type, mi.BSDFFlags.Null)
    while through & (crossings < MAX_NULL_CROSSINGS):
        ray = si.spawn_ray(ray.d)
        si = scene.ray_intersect(ray, mi.RayFlags.All, coherent=False)
        crossings += 1
        u1 = mi.sample_tea_float32(key, 3 * crossings)
        u2 = mi.Point2f(
            mi.sample_tea_float32(key, 3 * crossings + 1),
            mi.sample_tea_float32(key, 3 * crossings + 2),
        )
        bs, weight = si.bsdf().sample(ctx, si, u1, u2, si.is_valid())
        through = si.is_valid() & mi.has_flag(bs.sampled_type, mi.BSDFFlags.Null)
    hit = si.is_valid() & ~through
    c = cameras.params(k)
    lens = cameras.lens_offset(k, lens_u)
    lens_point = c.origin + c.left * lens.x + c.up * lens.y
    n = si.sh_frame.n
    # Camera frame (left, up, forward) -> OpenGL (right, up, backward).
    normal = mi.Vector3f(-dr.dot(n, c.left), dr.dot(n, c.up), -dr.dot(n, c.forward))
    ok = hit & (bs.pdf > 0) & dr.all(dr.isfinite(weight))
    env = si.emitter(scene).eval(si, ~si.is_valid())
    seen = si.emitter(scene).eval(si, hit | ~si.is_valid())
    return FirstHit(
        hit=hit,
        depth=dr.select(hit, dr.dot(si.p - c.origin, c.forward), 0.0),
        distance=dr.select(hit, dr.norm(si.p - lens_point), 0.0),
        normal=dr.select(hit, normal, 0.0),
        albedo=dr.select(ok, mi.Color3f(weight), 0.0),
        background=dr.select(si.is_valid(), 0.0, mi.Color3f(env)),
        emitter=dr.select(dr.any(mi.Color3f(seen) > 0.0), 1.0, 0.0),
    )


class AovFilms:
    """The pass's accumulators (one bin per pixel): (h, h z, h d) with the
    weight sums C, and where asked h n, h rho and the background."""

    def __init__(self, cameras: CameraArray, channels: tuple[str, ...], background: bool):
        self.coverage = Film(cameras, sub_bins=False, weights=True)
        wanted = {n: n in channels for n in ("normal", "albedo", "emitter")}
        wanted["background"] = background
        self.extra = {
            name: Film(cameras, sub_bins=False, weights=False) for name, on in wanted.items() if on
        }

    def splat(self, k: mi.UInt32, film: mi.Point2f, h: FirstHit) -> None:
        w = 1.0 / self.coverage.coverage(k, film)
        on = dr.select(h.hit, 1.0, 0.0)
        self.coverage.splat(k, film, mi.Color3f(on, h.depth, h.distance), w)
        for name, f in self.extra.items():
            f.splat(k, film, mi.Color3f(getattr(h, name)), w)

    def arrays(self) -> list:
        films = [self.coverage, *self.extra.values()]
        return [a for f in films for a in f.arrays]

    def images(self, channels: tuple[str, ...]) -> dict[str, dict[str, np.ndarray]]:
        """Per observer name: the channels as (H, W) or (H, W, 3) float32 arrays."""
        for f in (self.coverage, *self.extra.values()):
            f.spp = 1.0  # (sums as they are: the divisor is C)
        c = self.coverage.pixel_weights()
        s = self.coverage.pixel_sums()
        inv_c = np.divide(1.0, c, out=np.zeros_like(c), where=c > 0)[:, None]
        hits = s[:, 0]
        inv_h = np.divide(1.0, hits, out=np.zeros_like(hits), where=hits > 0)
        planes = {
            "alpha": s[:, 0] * inv_c[:, 0],
            "depth": s[:, 1] * inv_h,
            "distance": s[:, 2] * inv_h,
        }
        for name, f in self.extra.items():
            planes[name] = f.pixel_sums() * inv_c
        if "albedo" in planes:
            planes["albedo"] = np.clip(planes["albedo"], 0.0, 1.0)
        if "emitter" in planes:
            planes["emitter"] = planes["emitter"][:, 0]
        keep = set(channels) | ({"distance"} if "depth" in channels else set())
        keep |= {"background"} & set(planes)
        cams = self.coverage.cameras
        out: dict[str, dict[str, np.ndarray]] = {o.name: {} for o in cams.observers}
        for name, plane in planes.items():
            if name not in keep:
                continue
            flat = plane.astype(np.float32).reshape(cams.pixel_total, -1)
            for view, image in cams.split_pixels(flat).items():
                out[view][name] = image[..., 0] if image.shape[-1] == 1 else image
        return out


def mid_shutter(observers: list[Observer]) -> np.ndarray:
    """(K,) the time each observer's AOVs are taken at: the middle of its shutter."""
    return np.array([0.5 * (o.t0 + o.t1) for o in observers], dtype=np.float64)


def _pixel_ranges(cameras: CameraArray, members: np.ndarray) -> list[tuple[int, int]]:
    """[first, end) global pixel ranges of the observers ``members`` (bool, (K,)),
    adjacent observers merged."""
    ranges: list[tuple[int, int]] = []
    for k in np.flatnonzero(members):
        first = int(cameras.pixel_offsets_host[k])
        end = first + cameras.observers[k].pixel_count
        if ranges and ranges[-1][1] == first:
            ranges[-1] = (ranges[-1][0], end)
        else:
            ranges.append((first, end))
    return ranges


def render_aovs(
    scene: mi.Scene,
    cameras: CameraArray,
    channels: tuple[str, ...],
    spp: int,
    seed: int,
    max_lanes: int,
    bound=None,
    background: bool = False,
) -> tuple[dict[str, dict[str, np.ndarray]], dict]:
    """The AOVs ``channels`` (of mvpt.settings.AOVS, and "emitter"; "depth" adds "distance")
    of every observer from ``spp`` camera rays per pixel, and the pass's stats.
    ``bound``: the animation bound to the scene (None: static), posed at each
    observer's mid-shutter time; ``background``: also the environment's
    emission seen directly ("background", for RGBA).  Seeded by ``seed``."""
    t_start = time.perf_counter()
    films = AovFilms(cameras, channels, background)
    sequence = chunk_seed(seed, 0, SEQUENCE_SEED)
    bsdf_seed = chunk_seed(seed, 2, SEQUENCE_SEED)
    sampler = make_sampler("independent", spp)
    times = mid_shutter(cameras.observers)
    mid = mi.Float(times.astype(np.float32))
    poses = sorted(set(times.tolist())) if bound is not None else [None]
    rays = 0
    ci = 0
    for t in poses:
        if t is None:
            members = np.ones(cameras.count, dtype=bool)
        else:
            bound.set_time(t)
            members = times == t
        for first, end in _pixel_ranges(cameras, members):
            for start, count in chunks((end - first) * spp, spp, max_lanes):
                lane_seed = chunk_seed(seed, 1, SEQUENCE_SEED + ci)
                s = native_samples(
                    cameras, sampler, spp, first * spp + start, count, lane_seed,
                    (sequence, 0, True), vertex_strata=True,
                )  # fmt: skip
                lens = s.vertex().light if cameras.has_lens else s.lens
                # The BSDF samples: point s.index of one sequence for every pixel.
                everywhere = dr.zeros(mi.UInt32, count)
                bsdf_u = vertex_samples(everywhere, s.index, bsdf_seed, s.index_bits)
                key = (s.pixel * spp + s.sample) ^ dr.opaque(mi.UInt32, sequence)
                when = dr.gather(mi.Float, mid, s.observer)
                hit = first_hit(scene, cameras, s.observer, s.film, lens, when, bsdf_u, key)
                films.splat(s.observer, s.film, hit)
                dr.eval(*films.arrays())
                dr.sync_thread()
                rays += count
                ci += 1
    images = films.images(channels)
    stats = {
        "channels": list(channels),
        "spp": spp,
        "rays": rays,
        "time": "mid-shutter",
        "seconds": time.perf_counter() - t_start,
    }
    return images, stats


#: The AOVs the denoiser takes (mvpt.denoise): albedo and normal, and where
#: emission is seen directly (kept as rendered).
DENOISER_CHANNELS = ("albedo", "normal", "emitter")


def denoiser_features(
    scene: mi.Scene, observers: list[Observer], spp: int, seed: int, max_lanes: int,
    bound=None,
) -> dict[str, dict[str, np.ndarray]]:  # fmt: skip
    """The denoiser's features of every observer, from an AOV pass of ``spp`` rays
    per pixel (``bound``: the animation bound to the scene, as :func:`render_aovs`
    takes it): for renders that had none (``mvpt compare``)."""
    cameras = CameraArray(observers)
    images, _ = render_aovs(scene, cameras, DENOISER_CHANNELS, spp, seed, max_lanes, bound)
    return images
