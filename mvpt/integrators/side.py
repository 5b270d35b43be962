"""Side estimators: parts of the image estimated on their own, beside the main paths.

Each one renders its share of every static, uniform pass into a film of its
own and, when the render finishes, folds its estimate into the images:

- :class:`~mvpt.integrators.seen_emission.SeenEmission`: the emission seen
  directly (the paths then estimate the light reflected);
- :class:`~mvpt.integrators.unshared.UnsharedPaths`: multi-view, more
  independent paths in the pixels it cannot share, splatted into the pass's
  own film (its images need nothing folded in).

(The emitter control variate has no pass share nor film: its fixed beta is
an input of the half films' combination, mvpt.film.combine_halves.)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np


class SideEstimator(Protocol):
    #: Its entry in the stats (stats.json).
    key: str
    #: How it launches its chunks' traces (mvpt.integrators.frozen), set by the renderer.
    launch: Callable
    #: Where paths it traces add the emission seen directly
    #: (RenderContext.emission_map), set by the renderer.
    emission_map: object

    def plan(self, film, spp: int, timed: bool):
        """Before a pass of ``spp`` into ``film`` (``timed``: time mode): where
        its paths join that film, the map the pass's splats divide by
        (Chunk.extra_map); None where its film is its own."""

    def render_pass(self, spp: int, path_seconds: float | None = None) -> None:
        """Its share of a pass of ``spp`` samples per pixel whose paths took
        ``path_seconds`` (time mode; None in spp mode: reproducible counts)."""

    def add_to(self, images: dict[str, np.ndarray], n: float) -> dict[str, np.ndarray]:
        """The finished images (``n`` samples per pixel) with its estimate folded in."""

    def summary(self) -> dict: ...

    def nonfinite_count(self) -> int: ...

    # Pass sums (mvpt.integrators.sums): its film, per-pixel counts, counters.
    def sums(self) -> tuple[dict, dict, dict]:
        """Host copies: (arrays, counters, state)."""

    def add_sums(self, arrays: dict, counters: dict, state: dict | None) -> None:
        """Add sums of :meth:`sums`'s layout; ``state`` (None: keep its own) replaces its state."""

    def zero_sums(self) -> None: ...

    def skip_pass(self, spp: int) -> None:
        """Advance its counts as a pass of ``spp`` would in spp mode, rendering nothing
        (where a worker's pass starts: mvpt.integrators.sums)."""
