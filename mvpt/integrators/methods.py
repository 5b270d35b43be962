"""The rendering methods behind one interface, by name (:data:`METHODS`).

A method is prepared once per render (its constructor: options, tables, the
chunk bound) and then renders chunk after chunk into the films:

    method = METHODS[settings.method](scene, observers, settings, spp_pass, broken_time)
    ctx = method.context(scene, cameras, path, stats)       # once per render
    method.render_chunk(ctx, chunk)                          # per chunk

A chunk is a *trace* (Dr.Jit work only), launched by ``ctx.launch`` (traced,
or frozen: mvpt.integrators.frozen), and the host-side counting after it.

The pass schedule, the films and the side estimators are the Renderer's
(mvpt.integrators.renderer); a method only says how its samples are traced
and splatted, and which side estimators of its own it needs.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Protocol

import mitsuba as mi
import numpy as np

from ..camera import CameraArray
from ..job import RenderSettings
from ..observers import Observer
from ..sharing.cull import ViewCull
from ..sharing.materials import MaterialTable
from ..sharing.shift import Members
from . import fused, independent, multiview
from .context import Chunk, RenderContext
from .pathcore import PathSettings
from .timing import coincidence_groups
from .unshared import UnsharedPaths, extra_pixels, unshared_pixels
from .view_patterns import ViewPatterns

#: XORed into a multi-view chunk's seed (its random numbers differ from an
#: independent chunk's of the same pass).
MULTIVIEW_SEED = 0x5BD1E995


class Method(Protocol):
    """Built once per render, its prepare step:
    ``(scene, observers, settings, spp_pass, broken_time)``."""

    #: Its samples land in other views' pixels (it shares paths between two
    #: views or more): the pixels' weight sums vary.
    shifts_samples: bool
    #: Motion: coincident observers traced as one (None: each on its own).
    groups: np.ndarray | None
    #: Most lanes in one chunk.
    max_lanes: int

    def context(self, scene, cameras, path: PathSettings, stats: dict) -> RenderContext: ...

    def patterns(self, seed: int, spp: int) -> ViewPatterns | None:
        """The shared vertex's patterns of a uniform pass (None: off)."""

    def side_estimators(self, scene, cameras, settings: RenderSettings, path) -> list:
        """Its own side estimators of static, uniform renders (mvpt.integrators.side)."""

    def render_chunk(self, ctx: RenderContext, chunk: Chunk) -> None: ...


class Independent:
    """One independent path per native sample (mvpt.integrators.independent)."""

    shifts_samples = False
    groups = None

    def __init__(self, scene, observers, settings: RenderSettings, spp_pass: int, broken_time):
        self.max_lanes = settings.wavefront_size

    def context(self, scene, cameras, path, stats) -> RenderContext:
        return RenderContext(scene, cameras, path, stats)

    def patterns(self, seed: int, spp: int) -> None:
        return None

    def side_estimators(self, scene, cameras, settings, path) -> list:
        return []

    def render_chunk(self, ctx: RenderContext, chunk: Chunk) -> None:
        independent.render_chunk(ctx, chunk)


class Multiview:
    """Paths shared among the observers, fused in one kernel per chunk where the
    rig is small enough (mvpt.integrators.fused), in stages otherwise
    (mvpt.integrators.multiview)."""

    def __init__(
        self,
        scene: mi.Scene,
        observers: list[Observer],
        settings: RenderSettings,
        spp_pass: int,
        broken_time: bool,
    ):
        #: The only place the multi-view options are read.
        self.options = settings.multiview
        self.shifts_samples = settings.shares_paths and len(observers) > 1
        self.broken_time = broken_time
        self.groups = None
        if self.options.merge_coincident and self.shifts_samples:
            self.groups = coincidence_groups(observers)
        self.materials = MaterialTable(scene)
        #: Static passes share among every observer.
        self.all_members = Members.of(np.ones(len(observers), dtype=bool))
        # P prefixes expand to P * K pair lanes: bound those.  (Fused chunks
        # store no pair lanes, but were no faster with whole wavefronts.)
        self.max_lanes = max(spp_pass, settings.wavefront_size // len(observers))
        self.observer_count = len(observers)
        #: The unshared pixels' extra paths, built once (their pixels trace rays).
        self.unshared: list | None = None
        #: The staged layout's view table, built once (None: off, or every chunk fused).
        self.cull: ViewCull | None = None

    def context(self, scene, cameras, path, stats) -> RenderContext:
        staged = not fused.fits(self.options, self.materials, self.observer_count)
        if self.options.view_cull and self.shifts_samples and staged and self.cull is None:
            self.cull = ViewCull.for_scene(cameras, scene)
        if self.cull is not None:
            stats["view_cull"] = self.cull.stats()
        return RenderContext(scene, cameras, path, stats, self.options, self.materials, self.cull)

    def patterns(self, seed: int, spp: int) -> ViewPatterns | None:
        if not self.options.view_patterns:
            return None
        return ViewPatterns(seed, spp, self.observer_count)

    def side_estimators(
        self, scene, cameras: CameraArray, settings: RenderSettings, path: PathSettings
    ) -> list:
        """More paths in the pixels it cannot share (mvpt.integrators.unshared)."""
        o = self.options
        if not (o.unshared_paths and self.shifts_samples):
            return []
        if self.unshared is None:
            pixels = unshared_pixels(scene, cameras, self.materials, o.unshared_alpha)
            pixels = extra_pixels(pixels, cameras)
            self.unshared = []
            if pixels.any():
                self.unshared.append(
                    UnsharedPaths(scene, cameras, pixels, settings.seed, settings.wavefront_size)
                )
        for u in self.unshared:
            u.path = path
            u.vertex_strata = settings.first_vertex_strata
        return self.unshared

    def render_chunk(self, ctx: RenderContext, chunk: Chunk) -> None:
        step, stats = chunk.step, ctx.stats
        # A time at which one observer (or one group of coincident ones) is open
        # has nobody to shift to: the method is then path tracing, at its cost,
        # splatted into the group's open members.
        if step is not None and int(step.shares_host.sum()) <= 1 and not self.broken_time:
            for key in (*multiview.STAT_KEYS, "shared_outside_shutter"):
                stats.setdefault(key, 0)
            stats.setdefault("seconds_split", dict.fromkeys(multiview.TIME_KEYS, 0.0))
            receivers = 1
            if step.receiver_count_host is not None:
                receivers = int(step.receiver_count_host[step.traced_host].sum())
            stats["contributions"] += chunk.samples.count * receivers
            independent.render_chunk(ctx, chunk)
            return
        members = self.all_members if step is None else Members.of(step.shares_host)
        chunk = replace(chunk, seed=chunk.seed ^ MULTIVIEW_SEED, members=members)
        if fused.fits(self.options, self.materials, members.count):
            fused.render_chunk(ctx, chunk)
        else:
            multiview.render_chunk(ctx, chunk)


#: The methods by their name in job files (``render.method``).
METHODS: dict[str, type[Method]] = {"independent": Independent, "multiview": Multiview}
