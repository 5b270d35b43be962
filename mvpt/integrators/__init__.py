"""Integrators: the shared path-extension loop and the rendering methods.

- :mod:`.renderer`: :func:`render_job` and the :class:`Renderer` (prepare,
  passes, finish);
- :mod:`.schedule`: the passes (spp, time and adaptive modes, motion time
  steps), their seeds and film sequences;
- :mod:`.methods`: the methods by name (``METHODS``), each a prepare step and a
  ``render_chunk(ctx, chunk)``;
- :mod:`.side`: the side estimators folded into the finished images;
- :mod:`.interleaved`: :func:`render_interleaved`, several jobs in turn;
- :mod:`.aovs`: the first-hit AOVs, and the denoiser's features.
"""

from .aovs import DENOISER_CHANNELS, denoiser_features
from .interleaved import render_interleaved
from .renderer import Renderer, render_job

__all__ = [
    "DENOISER_CHANNELS",
    "Renderer",
    "denoiser_features",
    "render_interleaved",
    "render_job",
]
