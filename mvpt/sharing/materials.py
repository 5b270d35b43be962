"""Which surfaces can share a path, and how sharp their lobes are.

A BSDF at the shared vertex y decides two things (docs/derivations.md,
"Selection"): whether y is shared at all (never for BSDFs with a delta
lobe, nor for plugins we do not know), and the GGX/Beckmann roughness alpha
that sets the material selection exponent 1 / alpha.  Both are looked up per
lane from small tables indexed by the BSDF's registry id.

=================  =========================================================
plugin             treatment
=================  =========================================================
diffuse            DIFFUSE: delta = 0, p_mat = 1
roughconductor,    GLOSSY: alpha from ``eval_attribute_1("alpha")`` (textured
roughplastic,      alphas work), lobe peak = mirror direction of the view
roughdielectric    direction about the shading normal
principled         GLOSSY: alpha = roughness^2 (``eval_attribute_1("roughness")``)
twosided           as the BSDFs it wraps (Mitsuba forwards the attribute):
                   principled inside reads roughness, diffuse inside is
                   view-free on either side
blendbsdf          GLOSSY with the smallest alpha of its parts (conservative:
                   the sharper lobe shares less); DIFFUSE if both are diffuse
delta lobes        NONE (smooth conductor/dielectric/plastic, thindielectric)
anything else      NONE, with one warning naming the plugin
=================  =========================================================
"""

from __future__ import annotations

import re
import warnings

import drjit as dr
import mitsuba as mi

NONE, DIFFUSE, GLOSSY, GLOSSY_ROUGHNESS = 0, 1, 2, 3
#: How a BSDF's diffuse albedo is read (MaterialTable.diffuse_albedo): none
#: (a lobe that is all specular), Mitsuba's eval_diffuse_reflectance, or that
#: times (1 - metallic) (principled).
SPECULAR_ONLY, DIFFUSE_REFLECTANCE, PRINCIPLED_DIFFUSE = 0, 1, 2
#: A sharp lobe is left unshared only where the surface's diffuse albedo is
#: below this: where the lobe carries about as much light as a dielectric
#: coat's reflection (about 0.04-0.1) or more.  A plastic or principled
#: surface with a brighter base keeps sharing its diffuse part.
SHARP_DIFFUSE_LIMIT = 0.1
#: ... and only where alpha is below this share of the angle between
#: neighbouring views: a GGX lobe's reflected directions fall to half their
#: peak density about 1.3 alpha from it, so two views' lobes overlap until
#: they are about 2.6 alpha apart.
SHARP_SPREAD = 0.5
#: ... and only on rigs of at most this many views.  With more, the shared
#: vertex's light sample serves more views than the mixture bounce wastes
#: (measured: docs/derivations.md, "Sharp lobes").
SHARP_MAX_VIEWS = 2

_GLOSSY_PLUGINS = {"RoughConductor", "RoughPlastic", "RoughDielectric"}
_DIFFUSE_PLUGINS = {"SmoothDiffuse"}
_TWOSIDED = {"TwoSidedBRDF", "TwoSided"}
_PRINCIPLED = {"Principled", "PrincipledThin"}
_BLEND = {"BlendBSDF"}
#: BSDFs whose value and pdf depend on the view direction wi only through the
#: sign of cos(theta_i): Mitsuba's diffuse is R(uv) / pi cos(theta_o) (pdf
#: cos(theta_o) / pi) where cos(theta_i) > 0 and cos(theta_o) > 0, else 0;
#: twosided diffuse is the front or the back diffuse lobe by that sign.
_VIEW_FREE_PLUGINS = {"SmoothDiffuse"}
#: Glossy BSDFs without a diffuse part.
_SPECULAR_ONLY = {"RoughConductor", "RoughDielectric"}


def plugin_name(bsdf: mi.BSDF) -> str:
    """The class name at the start of a BSDF description ("RoughConductor[...")."""
    m = re.match(r"\s*([A-Za-z0-9_]+)", str(bsdf))
    return m.group(1) if m else "?"


def wrapped_names(bsdf: mi.BSDF) -> set[str]:
    """The plugins a twosided BSDF wraps ("brdf[0] = Principled BSDF", "brdf[1] = ...")."""
    return set(re.findall(r"brdf\[\d\]\s*=\s*([A-Za-z0-9_]+)", str(bsdf)))


def is_view_free(bsdf: mi.BSDF) -> bool:
    """Whether the BSDF depends on wi only through the sign of cos(theta_i)."""
    name = plugin_name(bsdf)
    if name in _TWOSIDED:
        inner = wrapped_names(bsdf)
        return bool(inner) and inner <= _VIEW_FREE_PLUGINS
    return name in _VIEW_FREE_PLUGINS


def _alphas(bsdf: mi.BSDF) -> list[float]:
    """Scalar alpha values found among a BSDF's parameters (for blendbsdf)."""
    out = []
    params = mi.traverse(bsdf)
    for key in params.keys():
        if re.search(r"alpha(_u|_v)?(\.value)?$", key):
            v = params[key]
            try:
                out.append(float(dr.min(v)[0] if dr.width(v) > 0 else v))
            except (TypeError, IndexError):
                pass
    return out


def diffuse_kind(bsdf: mi.BSDF) -> int:
    """How MaterialTable.diffuse_albedo reads the BSDF's diffuse albedo."""
    names = {plugin_name(bsdf)}
    if names <= _TWOSIDED:
        names = wrapped_names(bsdf) or names
    if names <= _SPECULAR_ONLY:
        return SPECULAR_ONLY
    return PRINCIPLED_DIFFUSE if names <= _PRINCIPLED else DIFFUSE_REFLECTANCE


def classify(bsdf: mi.BSDF) -> tuple[int, float]:
    """(mode, constant alpha or -1 to read it per lane) for one BSDF instance."""
    flags = bsdf.flags()
    if flags & mi.BSDFFlags.Delta:
        return NONE, -1.0
    name = plugin_name(bsdf)
    if name in _DIFFUSE_PLUGINS:
        return DIFFUSE, 0.0
    if name in _GLOSSY_PLUGINS:
        return GLOSSY, -1.0
    if name in _PRINCIPLED:
        return GLOSSY_ROUGHNESS, -1.0
    if name in _TWOSIDED:
        inner = wrapped_names(bsdf)
        if inner and inner <= _PRINCIPLED:
            return GLOSSY_ROUGHNESS, -1.0
        glossy = bool(flags & mi.BSDFFlags.Glossy)
        return (GLOSSY, -1.0) if glossy else (DIFFUSE, 0.0)
    if name in _BLEND:
        if not flags & mi.BSDFFlags.Glossy:
            return DIFFUSE, 0.0
        alphas = _alphas(bsdf)
        return (GLOSSY, min(alphas)) if alphas else (NONE, -1.0)
    return NONE, -1.0


class MaterialTable:
    """Per-BSDF sharing mode and alpha, gathered per lane by BSDF registry id."""

    def __init__(self, scene: mi.Scene):
        entries: dict[int, tuple[int, float]] = {}
        kinds: dict[int, int] = {}
        view_free_ids, one_sided = set(), set()
        unknown = set()
        for shape in scene.shapes():
            bsdf = shape.bsdf()
            if bsdf is None:
                continue
            rid = int(dr.reinterpret_array(mi.UInt32, mi.BSDFPtr(bsdf))[0])
            mode, alpha = classify(bsdf)
            name = plugin_name(bsdf)
            known = _GLOSSY_PLUGINS | _DIFFUSE_PLUGINS | _TWOSIDED | _PRINCIPLED | _BLEND
            if mode == NONE and not (bsdf.flags() & mi.BSDFFlags.Delta) and name not in known:
                unknown.add(name)
            entries[rid] = (mode, alpha)
            kinds[rid] = diffuse_kind(bsdf)
            if is_view_free(bsdf):
                view_free_ids.add(rid)
                if name not in _TWOSIDED:
                    one_sided.add(rid)
        for name in sorted(unknown):
            warnings.warn(
                f"BSDF plugin {name!r} is not known to mvpt's material selection; "
                "paths on it are not shared (rendered as by the independent method)",
                stacklevel=2,
            )
        size = max(entries, default=0) + 1
        modes, alphas, view_free = [NONE] * size, [-1.0] * size, [False] * size
        for rid, (mode, alpha) in entries.items():
            modes[rid], alphas[rid] = mode, alpha
            view_free[rid] = rid in view_free_ids
        self.mode = mi.UInt32(modes)
        self._diffuse_kind = mi.UInt32([kinds.get(rid, SPECULAR_ONLY) for rid in range(size)])
        self.alpha = mi.Float(alphas)
        self._view_free = mi.Bool(view_free)
        self.entries = entries
        #: Whether any surface has a glossy lobe (else p_mat = 1 everywhere).
        self.has_glossy = any(mode >= GLOSSY for mode, _ in entries.values())
        #: Whether every shareable surface is view-free and black from behind
        #: (one-sided diffuse): then no member of a shared vertex evaluates a
        #: lobe of its own, not even one that sees y from the other side of
        #: its shading normal than the native observer (there f_k = 0).
        self.all_view_free = all(
            rid in one_sided for rid, (mode, _) in entries.items() if mode != NONE
        )

    def _entry(self, si: mi.SurfaceInteraction3f, active) -> tuple:
        """(BSDF, registry id: the tables' index, the lanes whose BSDF is in the
        tables) at each lane's surface point; every table has one size."""
        bsdf = si.bsdf()
        rid = dr.reinterpret_array(mi.UInt32, bsdf)
        return bsdf, rid, mi.Bool(active) & si.is_valid() & (rid < dr.width(self.mode))

    def lookup(self, si: mi.SurfaceInteraction3f, active) -> tuple[mi.UInt32, mi.Float]:
        """(mode, alpha) of the BSDF at each lane's surface point (NONE where invalid)."""
        bsdf, rid, active = self._entry(si, active)
        mode = dr.gather(mi.UInt32, self.mode, rid, active)
        alpha_const = dr.gather(mi.Float, self.alpha, rid, active)
        alpha_attr = bsdf.eval_attribute_1("alpha", si, active & (mode == GLOSSY))
        rough = bsdf.eval_attribute_1("roughness", si, active & (mode == GLOSSY_ROUGHNESS))
        alpha = dr.select(alpha_const >= 0, alpha_const, alpha_attr)
        alpha = dr.select(mode == GLOSSY_ROUGHNESS, rough * rough, alpha)
        mode = dr.select(active, mode, NONE)
        # A glossy lobe with alpha 0 would be a mirror: do not share it.
        mode = dr.select((mode >= GLOSSY) & ~(alpha > 0), NONE, mode)
        return mode, alpha

    def diffuse_albedo(self, si: mi.SurfaceInteraction3f, active) -> mi.Float:
        """The largest channel of the diffuse albedo of the BSDF at each lane (0
        for a lobe that is all specular; a principled BSDF's base colour times
        1 - metallic)."""
        bsdf, rid, active = self._entry(si, active)
        kind = dr.gather(mi.UInt32, self._diffuse_kind, rid, active)
        c = bsdf.eval_diffuse_reflectance(si, active & (kind != SPECULAR_ONLY))
        albedo = dr.maximum(dr.maximum(c[0], c[1]), c[2])
        principled = active & (kind == PRINCIPLED_DIFFUSE)
        metallic = bsdf.eval_attribute_1("metallic", si, principled)
        albedo = dr.select(principled, albedo * (1.0 - metallic), albedo)
        return dr.select(active & (kind != SPECULAR_ONLY), albedo, 0.0)

    @staticmethod
    def sharp_for_rig(mode, alpha, spread, alpha_limit: float) -> mi.Bool:
        """A glossy lobe narrower than the rig: alpha below ``alpha_limit`` and
        below ``spread``, the angle between neighbouring views seen from the
        point.  A lobe about alpha wide reaches only the views within about
        alpha of the native one, so such a point gets little from the other
        views' paths (the unshared pixels' extra paths go there)."""
        return (mode >= GLOSSY) & (alpha < alpha_limit) & (alpha < spread)

    def too_sharp_to_share(self, si, mode, alpha, spread, alpha_limit: float) -> mi.Bool:
        """A point the multi-view method does not share: its lobe is sharp for
        a rig SHARP_SPREAD times as dense (the views' lobes then hardly
        overlap: the mixture bounce gives each view its own lobe's samples
        1 / K of the time, the other views' contributions are mostly noise),
        and its diffuse albedo is below SHARP_DIFFUSE_LIMIT (the lobe carries
        the light; docs/derivations.md, "Sharp lobes")."""
        sharp = self.sharp_for_rig(mode, alpha, SHARP_SPREAD * spread, alpha_limit)
        return sharp & (self.diffuse_albedo(si, sharp) < SHARP_DIFFUSE_LIMIT)

    def view_free(self, si: mi.SurfaceInteraction3f, active) -> mi.Bool:
        """Whether the BSDF at each lane depends on wi only through the sign of
        cos(theta_i) (:func:`is_view_free`): the members of a shared vertex then need no
        evaluation of their own (mvpt.integrators.estimator.SharedVertex)."""
        _, rid, active = self._entry(si, active)
        return dr.gather(mi.Bool, self._view_free, rid, active)
