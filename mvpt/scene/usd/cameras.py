"""UsdGeomCamera prims as mvpt observers.

A USD camera looks down its -Z with +Y up.  Lens and film are in tenths of a
scene unit (UsdGeomCamera's units); the field of view is their ratio,

    fov_x = 2 atan(horizontalAperture / (2 focalLength)),

horizontal as mvpt's ``fov``.  With ``fStop`` > 0 and ``focusDistance`` > 0
the camera is a thin lens of aperture radius

    r = (focalLength / 10) / (2 fStop)   (scene units)

focused at ``focusDistance``.  The film is the stage's render settings'
resolution (``aspectRatioConformPolicy`` applied to the apertures), else 256
pixels wide at the apertures' aspect; aperture offsets shift the principal
point.  ``clippingRange``'s near end is the near clip where authored; its far
end is not mapped.  ``shutter:open``/``close`` (time codes around the rest
time) are the exposure.  An animated camera (transform or lens over time) is
a :class:`~mvpt.scene.animation.CameraTrack` of the first camera.
"""

from __future__ import annotations

import math

import numpy as np

from ...observers import Observer
from ..animation import CameraTrack
from ..importing import Names, framing_camera

#: The width of a camera's film where the stage has no render settings.
DEFAULT_WIDTH = 256


def render_settings(stage, found: list):
    """The stage's UsdRenderSettings (its metadata's, else the first of ``found``,
    the RenderSettings prims of the walk), or None."""
    from pxr import UsdRender

    settings = UsdRender.Settings.GetStageRenderSettings(stage)
    if settings:
        return settings
    return UsdRender.Settings(found[0]) if found else None


def camera_prims(prims: list, settings) -> list:
    """The cameras in order: the render settings' camera first, then stage order."""
    if settings:
        targets = settings.GetCameraRel().GetForwardedTargets()
        if targets:
            first = [p for p in prims if p.GetPath() == targets[0]]
            return first + [p for p in prims if p.GetPath() != targets[0]]
    return list(prims)


def observers(prims: list, clock, settings, fallbacks) -> list[Observer]:
    """One observer per camera prim, named by the prim (its path where names repeat)."""
    names = [p.GetName() for p in prims]
    paths = Names()
    out = []
    for prim, name in zip(prims, names, strict=True):
        if names.count(name) > 1:
            name = paths.path(prim.GetPath())
        out.append(observer(prim, clock, settings, fallbacks, name))
    return out


def observer(prim, clock, settings, fallbacks, name: str) -> Observer:
    """The observer of a UsdGeomCamera at the rest time."""
    from pxr import Usd, UsdGeom

    path = prim.GetPath()
    usd = UsdGeom.Camera(prim)
    cam = usd.GetCamera(Usd.TimeCode(clock.rest_code))
    if usd.GetProjectionAttr().Get() == UsdGeom.Tokens.orthographic:
        fallbacks.add("orthographic projection is not mapped: a perspective camera", path)
    width, height, policy = _film(cam, settings)
    h_ap = _conformed_aperture(cam, width, height, policy, path, fallbacks)
    origin, target, up, fov = pose(prim, clock, clock.rest_code, width, height, policy)
    focal = float(cam.focalLength) / 10.0  # tenths of a scene unit -> scene units
    aperture_radius, focus = 0.0, 1.0
    if cam.fStop > 0.0:
        if cam.focusDistance > 0.0:
            aperture_radius = focal / (2.0 * float(cam.fStop))
            focus = float(cam.focusDistance)
        else:
            fallbacks.add("fStop without a focusDistance: a pinhole camera", path)
    # Aperture offsets (tenths of a unit, x right, y up) move the window: the optical
    # axis crosses the film at the centre minus the offset, in pixels W / h_ap.
    principal = None
    off_x, off_y = float(cam.horizontalApertureOffset), float(cam.verticalApertureOffset)
    if off_x or off_y:
        px = width / h_ap
        principal = (0.5 * width - off_x * px, 0.5 * height + off_y * px)
    ratio = _exposure(usd)
    if abs(ratio - 1.0) > 1e-6:
        fallbacks.add(f"exposure (an image scale of {ratio:g}) is not mapped: 1", path)
    shutter_open = float(usd.GetShutterOpenAttr().Get())
    shutter_close = float(usd.GetShutterCloseAttr().Get())
    near = {}
    if usd.GetClippingRangeAttr().HasAuthoredValue():
        near = {"near_clip": float(cam.clippingRange.min)}
    return Observer(
        name=name,
        origin=origin,
        target=target,
        up=up,
        fov=fov,
        width=width,
        height=height,
        aperture_radius=aperture_radius,
        focus_distance=focus,
        t0=clock.seconds(clock.rest_code + shutter_open),
        t1=clock.seconds(clock.rest_code + max(shutter_close, shutter_open)),
        principal_point=principal,
        **near,
    )


def pose(prim, clock, code: float, width: int, height: int, policy: str | None):
    """(origin, target, up, fov) of a camera prim at time code ``code``."""
    from pxr import Usd, UsdGeom

    cam = UsdGeom.Camera(prim).GetCamera(Usd.TimeCode(code))
    m = clock.world(prim, code)
    origin = m[:3, 3]
    forward = m[:3, :3] @ np.array([0.0, 0.0, -1.0])
    forward /= np.linalg.norm(forward)
    up = m[:3, :3] @ np.array([0.0, 1.0, 0.0])
    h_ap = _conformed_aperture(cam, width, height, policy, None, None)
    fov = math.degrees(2.0 * math.atan(0.5 * h_ap / float(cam.focalLength)))
    distance = float(cam.focusDistance) if cam.focusDistance > 0 else 1.0
    return _vec(origin), _vec(origin + distance * forward), _vec(up / np.linalg.norm(up)), fov


def camera_track(prim, clock, base: Observer, settings) -> CameraTrack | None:
    """The first camera's animation (transform, focal length, apertures), or None."""
    from pxr import UsdGeom

    usd = UsdGeom.Camera(prim)
    codes = set(clock.xform_codes(prim) or ())
    lens = (usd.GetFocalLengthAttr(), usd.GetHorizontalApertureAttr(), usd.GetFocusDistanceAttr())
    varying = bool(codes) or any(a.ValueMightBeTimeVarying() for a in lens)
    if not varying:
        return None
    for a in lens:
        codes.update(float(c) for c in a.GetTimeSamples())
    _, _, policy = _film(usd.GetCamera(), settings)

    def at(seconds: float):
        code = seconds * clock.per_second
        return pose(prim, clock, code, base.width, base.height, policy)

    return CameraTrack(at, tuple(clock.seconds(c) for c in clock.key_codes(codes)))


def stage_framing_camera(stage, clock, z_up: bool) -> Observer:
    """A camera that frames the stage's bounds at rest from the front (+Z; -Y on
    Z-up stages): :func:`mvpt.scene.importing.framing_camera`."""
    from pxr import Usd, UsdGeom

    purposes = [UsdGeom.Tokens.default_, UsdGeom.Tokens.render]
    cache = UsdGeom.BBoxCache(Usd.TimeCode(clock.rest_code), purposes)
    box = cache.ComputeWorldBound(stage.GetPseudoRoot()).ComputeAlignedRange()
    if box.IsEmpty():
        return framing_camera(None, None, z_up=z_up, t=clock.rest_seconds)
    return framing_camera(box.GetMin(), box.GetMax(), z_up=z_up, t=clock.rest_seconds)


def _exposure(usd) -> float:
    """UsdGeomCamera's imaging ratio: responsivity 2^exposure time (iso / 100) / fStop^2."""
    get = [
        usd.GetExposureResponsivityAttr().Get(),
        usd.GetExposureAttr().Get(),
        usd.GetExposureTimeAttr().Get(),
        usd.GetExposureIsoAttr().Get(),
        usd.GetExposureFStopAttr().Get(),
    ]
    resp, ev, time, iso, stop = (1.0, 0.0, 1.0, 100.0, 1.0) if None in get else map(float, get)
    return resp * 2.0**ev * time * (iso / 100.0) / (stop * stop)


def _film(cam, settings) -> tuple[int, int, str | None]:
    """(width, height, conform policy): the render settings', else 256 wide."""
    if settings:
        res = settings.GetResolutionAttr().Get()
        if settings.GetResolutionAttr().HasAuthoredValue() and res is not None:
            return int(res[0]), int(res[1]), str(settings.GetAspectRatioConformPolicyAttr().Get())
    aspect = float(cam.horizontalAperture) / float(cam.verticalAperture)
    return DEFAULT_WIDTH, max(1, round(DEFAULT_WIDTH / aspect)), None


def _conformed_aperture(cam, width: int, height: int, policy, path, fallbacks) -> float:
    """The horizontal aperture after UsdRenderSettings' aspectRatioConformPolicy."""
    h_ap, v_ap = float(cam.horizontalAperture), float(cam.verticalAperture)
    image, aperture = width / height, h_ap / v_ap
    if policy == "expandAperture" and image > aperture:
        return v_ap * image
    if policy == "cropAperture" and image < aperture:
        return v_ap * image
    if policy == "adjustApertureWidth":
        return v_ap * image
    if policy == "adjustPixelAspectRatio" and fallbacks is not None:
        fallbacks.add("adjustPixelAspectRatio is not mapped: square pixels", path)
    return h_ap


def _vec(a) -> tuple[float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]))
