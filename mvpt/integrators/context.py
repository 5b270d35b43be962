"""What a method's ``render_chunk`` is given: the render's context and one chunk.

Every method (independent, multi-view staged, multi-view fused) has the same
signature, ``render_chunk(ctx: RenderContext, chunk: Chunk) -> None``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import drjit as dr
import mitsuba as mi

from ..camera import CameraArray
from ..film import Film
from .frozen import traced
from .pathcore import PathSettings
from .wavefront import NativeSamples


@dataclass
class RenderContext:
    """The same for every chunk of a render."""

    scene: mi.Scene
    cameras: CameraArray
    path: PathSettings
    #: Counters and timings, summed over the chunks (stats.json).
    stats: dict = field(default_factory=dict)
    #: Multi-view only: its settings and the scene's material table.
    options: object | None = None
    materials: object | None = None
    #: Multi-view, staged layout: the observers each hit may see (mvpt.sharing.cull;
    #: None: every member is tested).
    cull: object | None = None
    #: Staged layout: the share of the last chunk's pair lanes that failed the
    #: cheap tests (mvpt.integrators.multiview.candidate_pairs; 1 at first).
    failing_pairs: float = 1.0
    #: How a method runs its chunk's trace: ``launch(trace, ctx, chunk)``, traced
    #: every time or frozen (mvpt.integrators.frozen).
    launch: Callable = traced
    #: Static passes with the emission seen directly on its own
    #: (mvpt.integrators.seen_emission): per global pixel, 1 where the paths
    #: add a camera ray's own hit's emission, 0 where that estimator does;
    #: None: the paths add it everywhere.
    emission_map: mi.Float | None = None

    def first_emission(self, film: Film, k: mi.UInt32, x: mi.Point2f, active=True):
        """The weight of the emission seen directly by a path whose film point is
        x in observer k (``emission_map`` at x's pixel; 0 off the film), or None: 1."""
        if self.emission_map is None:
            return None
        return film.pixel_value(self.emission_map, k, x, active)


@dataclass
class Chunk:
    """One chunk of native samples and where it goes."""

    film: Film
    sampler: mi.Sampler
    samples: NativeSamples
    seed: int
    #: Adaptive passes: the native density n(p) / n_ref of every pixel (None: D = 1);
    #: the emission seen directly: its pass's film points per pixel (Film.splat's tap_map).
    density_map: mi.Float | None = None
    #: Motion passes: the chunk's time, who is open, the time weights.
    step: object | None = None
    #: Multi-view: the observers that share paths here (all, or those open at t).
    members: object | None = None
    #: Multi-view, uniform passes: the shared vertex's samples from one pattern per pass.
    patterns: object | None = None
    #: Static passes with extra paths in the unshared pixels (mvpt.integrators.unshared):
    #: per global pixel, the pass's film points over its native ones (1 + e_p / spp);
    #: every splat at a point of pixel p is divided by it (Film.splat).
    extra_map: mi.Float | None = None

    def evaluate(self, *more) -> None:
        """The end of a chunk's trace: its splats, the sampler's next state and
        ``more`` (counters) in one kernel (a frozen launch writes the state back)."""
        self.sampler.schedule_state()
        dr.eval(*self.film.arrays, *more)
