"""Render settings, each declared once.

Every setting is a dataclass field declared with :func:`option`: its type (the
annotation), default, bounds or choices and one line of help.  From those
declarations come the TOML keys of job files and their type checks
(:func:`from_table`), validation (:func:`check`), the flags of ``mvpt render``
(:mod:`mvpt.cli`) and the reference table ``docs/options.md`` (:mod:`mvpt.options_doc`).
Adding a setting is one field here plus its use.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import types
import typing
from dataclasses import dataclass, field
from typing import Any

from .errors import MvptError
from .observers import Observer, open_together
from .values import as_bool, as_float, as_int, as_str, as_table, bad_type, check_keys, rekey

METHODS = ("auto", "independent", "multiview")
#: MIS weights of the multi-view method (see mvpt.sharing.weights).
WEIGHT_MODES = ("unbiased", "paper", "selected")
SAMPLERS = ("independent", "stratified", "multijitter", "orthogonal", "ldsampler")
FILM_STRATA = ("shared", "per-pixel", "off")
#: Whether time-budget multi-view renders measure if sharing pays (mvpt.integrators.choice).
SHARE_CHOICES = ("spread", "measured", "always")
BACKENDS = ("llvm", "cuda")
#: Extra channels per view from the first hit of the camera rays (mvpt.integrators.aovs).
AOVS = ("depth", "normal", "albedo", "alpha")

#: Help panels of ``mvpt render --help`` (None: the everyday options).
TUNING = "Tuning and study options"
STUDY = "Multi-view study switches"
WORKERS = "Workers and clusters"


@dataclass(frozen=True)
class Option:
    """What a field declares beyond its type and default."""

    help: str
    choices: tuple[str, ...] | None = None
    #: Bounds: ``value >= min`` and ``value > above``.
    min: float | None = None
    above: float | None = None
    #: CLI flag (default ``--name-with-dashes``), a short alias, the value's placeholder.
    flag: str | None = None
    short: str | None = None
    metavar: str | None = None
    panel: str | None = None
    #: Booleans: also a ``--no-`` flag.
    negatable: bool = True
    toml: bool = True
    cli: bool = True
    #: How the default reads in help and docs, where ``repr`` would not say it.
    default_text: str | None = None


def option(default: Any, help: str, **declared: Any) -> Any:
    """A dataclass field with its :class:`Option` in the field's metadata."""
    return field(default=default, metadata={"option": Option(help, **declared)})


@dataclass(frozen=True)
class Spec:
    """One declared field: name, base type (int, float, str, bool or a settings
    class), whether None is allowed, default and declaration."""

    name: str
    kind: type
    optional: bool
    default: Any
    option: Option

    @property
    def flag(self) -> str:
        return self.option.flag or "--" + self.name.replace("_", "-")

    @property
    def default_text(self) -> str | None:
        """The default as help and docs say it; None where there is nothing to say."""
        if self.option.default_text is not None:
            return self.option.default_text
        if isinstance(self.default, bool):
            return "on" if self.default else "off"
        return None if self.default is None else str(self.default)


@functools.cache
def specs(cls: type) -> tuple[Spec, ...]:
    """The declared fields of a settings class, in declaration order."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        if "option" not in f.metadata:
            continue
        kind, optional = hints[f.name], False
        if isinstance(kind, types.UnionType) or typing.get_origin(kind) is typing.Union:
            args = [a for a in typing.get_args(kind) if a is not type(None)]
            kind, optional = args[0], len(args) < len(typing.get_args(kind))
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        out.append(Spec(f.name, kind, optional, default, f.metadata["option"]))
    return tuple(out)


def _is_settings(kind: type) -> bool:
    return dataclasses.is_dataclass(kind)


_READERS = {int: as_int, float: as_float, str: as_str, bool: as_bool}


def from_table(cls: type, table: Any, prefix: str, source: str | None) -> dict[str, Any]:
    """The fields of ``cls`` given in a job table, each type-checked; nested
    settings classes (``[render.multiview]``) are built from their own table."""
    table = as_table(table, prefix.rstrip("."), source)
    by_name = {s.name: s for s in specs(cls) if s.option.toml}
    check_keys(table, tuple(by_name), prefix, source)
    values = {}
    for name, value in table.items():
        spec, key = by_name[name], f"{prefix}{name}"
        if _is_settings(spec.kind):
            nested = from_table(spec.kind, value, f"{key}.", source)
            try:
                values[name] = spec.kind(**nested)
            except MvptError as e:
                raise rekey(e, "", source) from None
        else:
            values[name] = _READERS[spec.kind](value, key, source)
    return values


def check(settings: Any, prefix: str = "") -> None:
    """Raise MvptError for the first declared field whose value is off its
    declaration (type, choices, bounds); the key is ``prefix`` + the name."""
    for spec in specs(type(settings)):
        value, key, o = getattr(settings, spec.name), prefix + spec.name, spec.option
        if value is None and spec.optional:
            continue
        if _is_settings(spec.kind):
            if not isinstance(value, spec.kind):
                raise MvptError("must be a table of options", key=key)
            continue
        if spec.kind not in _READERS:  # checked by its own parser (a resolution)
            continue
        _check_type(value, spec.kind, key)
        if o.choices is not None and value not in o.choices:
            what = spec.name.replace("_", " ")
            raise MvptError(f"unknown {what} {value!r}; use one of {', '.join(o.choices)}", key=key)
        number = "a whole number" if spec.kind is int else "a number"
        if o.min is not None and not value >= o.min:
            raise MvptError(f"must be {number} >= {o.min:g}, got {value!r}", key=key)
        if o.above is not None and not value > o.above:
            raise MvptError(f"must be {number} > {o.above:g}, got {value!r}", key=key)


def _check_type(value: Any, kind: type, key: str) -> None:
    if kind is bool:
        ok = isinstance(value, bool)
    elif kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif kind is float:
        ok = isinstance(value, int | float) and not isinstance(value, bool)
    else:
        ok = isinstance(value, kind)
    if not ok:
        expected = {bool: "true or false", int: "a whole number", float: "a number"}
        raise bad_type(value, expected.get(kind, f"a {kind.__name__}"), key, None)


# ---------------------------------------------------------------------------
# The settings
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class MultiviewSettings:
    """Switches of the multi-view method (job table ``[render.multiview]``)."""

    share: bool = option(
        True,
        "Share paths between views (off: the independent method in distribution).",
        panel=STUDY,
    )
    #: With the unbiased weight a contribution is at most the native estimate,
    #: so this roulette is not needed against fireflies (docs/derivations.md).
    jacobian_selection: bool = option(
        False, "Roulette on the shift's Jacobian (paper eq. 13).", panel=STUDY
    )
    #: The mixture bounce already bounds each member's BSDF weight.
    material_selection: bool = option(
        False, "Roulette on the BSDF lobe overlap (paper eqs. 15-17).", panel=STUDY
    )
    share_emitters: bool = option(True, "Share points on emitters seen directly.", panel=STUDY)
    unshared_paths: bool = option(
        True,
        "More paths in pixels that see a surface the method cannot share (delta, or glossy "
        "below unshared_alpha): extra independent paths, splatted into the pass's film with "
        "its shared paths; static renders.",
        panel=STUDY,
    )
    unshared_alpha: float = option(
        0.05,
        "GGX/Beckmann alpha below which a glossy lobe sharper than the angle between "
        "neighbouring views gets more paths (unshared_paths) and, if dark and on a two-view "
        "rig, is not shared (share_sharp_lobes).",
        min=0,
        metavar="ALPHA",
        panel=STUDY,
    )
    share_sharp_lobes: bool = option(
        False,
        "Share the glossy vertices of a two-view rig whose lobe is dark and sharp: alpha below "
        "unshared_alpha and half the angle between the views seen from the vertex, diffuse "
        "albedo below 0.1 (off: such points are the independent method's, in both views alike).",
        panel=STUDY,
    )
    #: A shared vertex's bounce is drawn from the mixture of the members' lobes:
    #: on a sharp lobe a view gets its own lobe's samples 1/K of the time.
    share_min_alpha: float = option(
        0.0,
        "Share no glossy vertex whose GGX/Beckmann alpha is below this (0: share every "
        "glossy lobe); such points are the independent method's, in every view alike.",
        min=0,
        metavar="ALPHA",
        panel=STUDY,
    )
    #: Lower error per pixel, but correlated between pixels (worse over blocks).
    view_patterns: bool = option(
        False,
        "The shared vertex's bounce and light samples from one pattern per pass, the same in "
        "every pixel (static, uniform passes).",
        panel=STUDY,
    )
    weights: str = option(
        "unbiased",
        "MIS weights: unbiased, or the biased approximations paper (eq. 19) and selected, for "
        "studies.",
        choices=WEIGHT_MODES,
        panel=STUDY,
    )
    merge_coincident: bool = option(
        True,
        "Motion: frames of one still camera open at a time t are one camera there (one path per "
        "pixel, added to each open frame).",
        panel=STUDY,
    )
    #: The same estimator either way (the fused kernel's size does not grow with the rig;
    #: each of its prefixes runs through every member, the stages only the culled pairs).
    fused_max_members: int = option(
        64,
        "Chunks shared among at most this many observers run as one fused kernel, larger ones in "
        "stages; 0: always in stages.",
        min=0,
        metavar="M",
        panel=STUDY,
    )

    #: Exact: the table drops only observers that fail the cheap tests.
    view_cull: bool = option(
        True,
        "Staged layout: give each shared hit pair lanes only for the views that may see it "
        "(a table by position and normal); off: every view is tested.",
        panel=STUDY,
    )

    def __post_init__(self):
        check(self, "render.multiview.")

    @staticmethod
    def from_dict(options: Any) -> MultiviewSettings:
        """``options`` (a dict of switches, or already MultiviewSettings) checked."""
        if isinstance(options, MultiviewSettings):
            return options
        if not isinstance(options, dict):
            raise MvptError("must be a table of options", key="render.multiview")
        known = tuple(s.name for s in specs(MultiviewSettings))
        check_keys(options, known, "render.multiview.", None)
        return MultiviewSettings(**options)


@dataclass
class RenderSettings:
    """How to render (job table ``[render]``).  ``spp`` and ``time`` exclude each
    other in job files; in code ``time`` wins if set."""

    method: str = option(
        "auto",
        "auto: multiview where more than one observer is open at a time, else independent; "
        "independent: one path per sample per view; multiview: paths shared between views.",
        choices=METHODS,
    )
    #: Sharing loses on spheres of views (each pair too far apart) and on some
    #: scenes (sharp gloss); the pilots' fixed costs outweigh their gain at short
    #: budgets: the rig's spread decides by default (docs/tuning.md, "share_choice").
    share_choice: str = option(
        "spread",
        "Time-budget multi-view renders: spread: views whose optical axes are, on median, "
        "more than 30 degrees from their nearest neighbour's (wide orbits, spheres of few "
        "views), or more than 5 in a rig of more views than run fused (a capture around an "
        "object), render with the independent method, the others share; "
        "measured: a short pilot of the independent method and of the multi-view method "
        "(on half-size films, discarded) predicts each one's error at the budget from its "
        "half films and speed, and the rest of the budget goes to the better one (no choice "
        "where the pilots would take over 10 % of the budget); always: share throughout.  "
        "stats.json: share_choice.  spp mode, adaptive renders and workers always share.",
        choices=SHARE_CHOICES,
        metavar="MODE",
        panel=TUNING,
    )
    spp: int = option(16, "Samples per pixel per view.", min=1, metavar="N")
    time: float | None = option(
        None, "Render for this many seconds instead of a fixed spp.", above=0, metavar="SECONDS"
    )
    seed: int = option(0, "Random seed.", min=0, metavar="S")
    backend: str | None = option(
        None,
        "Dr.Jit backend: llvm (CPU) or cuda (NVIDIA GPU).",
        choices=BACKENDS,
        default_text="llvm, or $MVPT_BACKEND",
    )
    threads: int | None = option(
        None,
        "CPU threads of the LLVM backend (with --workers: of each worker).",
        min=1,
        metavar="N",
        default_text="Dr.Jit's (workers: the cores shared out)",
    )
    quiet: bool = option(
        False, "No progress bar; only the summary line.", short="-q", negatable=False, toml=False
    )
    max_depth: int = option(8, "Longest path in bounces.", min=1, metavar="D")
    adaptive: bool = option(
        False,
        "Adaptive sampling: two uniform pilot passes, then samples where the estimated error is; "
        "stops at spp (on average), time or target_error.",
    )
    target_error: float | None = option(
        None,
        "With adaptive: stop once the mean relative error estimate is below this (e.g. 0.02).",
        above=0,
        metavar="E",
    )
    rr_depth: int = option(
        5, "Russian roulette from this depth on.", min=1, metavar="D", panel=TUNING
    )
    sampler: str = option(
        "independent",
        "Mitsuba sampler of the samples not taken from the Sobol sequences (film_strata, "
        "vertex_strata): the lens and the path beyond the first vertex, or everything "
        "with film_strata off.  The stratified ones bake the pass's spp into the kernels "
        "(one compile per pass size).",
        choices=SAMPLERS,
        metavar="NAME",
        panel=TUNING,
    )
    #: Bounds memory.
    wavefront_size: int = option(
        1 << 22, "Largest number of samples in one wavefront.", min=1024, metavar="N", panel=TUNING
    )
    freeze_kernels: bool = option(
        True,
        "Record each chunk's kernels once and replay them (Dr.Jit's dr.freeze) instead of "
        "tracing their Python at every launch; same images.",
        panel=TUNING,
    )
    #: Passes are the unit of checkpoints and of workers (mvpt.integrators.sums).
    pass_spp: int | None = option(
        None,
        "spp mode: passes of at most N samples per pixel (a checkpoint can be written after each"
        " pass); the film points follow their sequences across passes.",
        min=1,
        metavar="N",
        default_text="one pass (two halves with the control variate)",
        panel=TUNING,
    )
    #: None: on for adaptive and motion renders, whose halves are independent
    #: anyway; off for static ones, whose film points then follow one sequence.
    control_variate: bool | None = option(
        None,
        "Correct each pixel by how far its sum of sample weights fell from its expectation (two "
        "independent half films; unbiased).",
        default_text="on for adaptive and motion",
        panel=TUNING,
    )
    emitter_control_variate: bool = option(
        True,
        "Where control_variate is off and seen_emission is 0: correct pixels inside a light seen "
        "directly by their weight sums, with a beta from rays through the pixel corners.",
        flag="--emitter-cv",
        panel=TUNING,
    )
    film_strata: str = option(
        "shared",
        "Film points stratified over all passes by a Sobol sequence: one pattern per view "
        "(shared), one per pixel (per-pixel), or the sampler's (off).",
        choices=FILM_STRATA,
        metavar="MODE",
        panel=TUNING,
    )
    vertex_strata: bool = option(
        True,
        "The first vertex's light, bounce and lobe samples from the film points' Sobol sequence, "
        "stratified jointly with them (needs film_strata).",
        panel=TUNING,
    )
    seen_emission: float = option(
        0.03,
        "Share of the time (or of the path samples) for camera rays that estimate the emission "
        "seen directly, in pixels a light's edge may cross (pixels inside a light get one such "
        "ray a path sample; elsewhere, the sky included, the paths do it); 0: the paths do it "
        "everywhere.",
        min=0,
        metavar="SHARE",
        panel=TUNING,
    )
    aov: str | None = option(
        None,
        "Extra channels of every view's EXR from the first hit of its camera rays, comma-separated "
        "(depth: along the axis and along the ray, normal: camera space, albedo, alpha): a "
        "separate pass of aov_spp rays per pixel, noise-free but for antialiasing.",
        metavar="LIST",
        default_text="none",
    )
    rgba: bool = option(
        False,
        "RGBA views: alpha from the first hit, the environment seen directly made transparent "
        "(EXR premultiplied, PNG straight), as NeRF synthetic data has.",
    )
    aov_spp: int = option(
        16,
        "Camera rays per pixel of the AOV pass (aov, rgba): one Sobol sequence per pixel.",
        min=1,
        metavar="N",
        panel=TUNING,
    )
    multiview: MultiviewSettings = field(
        default_factory=MultiviewSettings,
        metadata={"option": Option("Switches of the multi-view method.", cli=False)},
    )
    #: Set where "auto" is resolved (mvpt.api._load): what was asked, for stats.json.
    method_asked: str | None = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        self.multiview = MultiviewSettings.from_dict(self.multiview)

    def for_observers(self, observers: list[Observer]) -> RenderSettings:
        """A copy with method "auto" resolved: multiview where two observers are
        open at a time, independent otherwise (itself if the method is not auto)."""
        if self.method != "auto":
            return self
        method = "multiview" if open_together(observers) else "independent"
        return dataclasses.replace(self, method=method, method_asked="auto")

    def validate(self) -> RenderSettings:
        """Raise MvptError naming the first bad setting; return self when all is well."""
        if isinstance(self.multiview, dict):  # assigned after construction
            self.multiview = MultiviewSettings.from_dict(self.multiview)
        check(self)
        if self.target_error is not None and not self.adaptive:
            raise MvptError("needs adaptive sampling (--adaptive)", key="target_error")
        self.aov_names()
        return self

    @property
    def shares_paths(self) -> bool:
        """Whether the render shares paths between views: the multi-view method
        with ``multiview.share`` on (resolve "auto" with :meth:`for_observers` first)."""
        return self.method == "multiview" and self.multiview.share

    @property
    def first_vertex_strata(self) -> bool:
        """Whether the first vertex's samples come from the film points' Sobol
        sequences: ``vertex_strata``, which needs ``film_strata``."""
        return self.vertex_strata and self.film_strata != "off"

    def aov_names(self) -> tuple[str, ...]:
        """The channels of the AOV pass, in AOVS order: ``aov`` parsed, and alpha
        for ``rgba``; () for none.  Raises MvptError for an unknown name."""
        names = set()
        for part in (self.aov or "").split(","):
            name = part.strip().lower()
            if not name:
                continue
            if name not in AOVS:
                close = difflib.get_close_matches(name, AOVS, n=1)
                hint = f"did you mean {close[0]!r}? " if close else ""
                raise MvptError(
                    f"unknown AOV {name!r}; {hint}use any of {', '.join(AOVS)}", key="aov"
                )
            names.add(name)
        if self.rgba:
            names.add("alpha")
        return tuple(n for n in AOVS if n in names)


def field_names(cls: type) -> tuple[str, ...]:
    return tuple(s.name for s in specs(cls))


# Job.with_overrides takes the names of both: they must not clash.
assert not set(field_names(RenderSettings)) & set(field_names(MultiviewSettings))
