"""Chunk kernels recorded once and replayed (Dr.Jit's ``dr.freeze``).

Dr.Jit traces a chunk's Python again at every launch; on scenes of many BSDFs
that tracing costs more than the kernel on small films.  A frozen launch
records the kernels of the first call and, on later calls whose inputs match,
replays them without running the Python.  A method's chunk is written as a
*trace* (``trace(ctx, chunk) -> arrays``: only Dr.Jit work, no host reads, no
timers, no stats) and the host-side rest (timings, counters read from the
returned arrays) after it; :class:`Launch` runs the trace, traced or frozen.

What a recording depends on, so a replay is only made where the code is the same:

- the arguments' PyTrees (``RenderContext``, ``Chunk``, ``NativeSamples``,
  ``PathSettings``, the multi-view options: their Python values are in the
  key; the per-chunk seeds are passed as opaque ``UInt32`` arrays instead);
- the other objects they hold (films, the camera and material tables): by
  identity, their Dr.Jit arrays handed over as inputs (:func:`jit_leaves`).
  Their Python state is fixed for their lifetime, and each renderer has its own
  :class:`Launch`, cleared whenever its films or its motion set-up change.

- the sampler's class and, but for the independent sampler, its sample count
  (the stratified ones bake it into the code), and Dr.Jit's thread count.

The lane count is not in the key: a recording replays at any width (a trace
reads widths from its arrays, never ``samples.count``; a film scatter keeps
the reduce mode its recording chose, the same sums in another order).
Motion passes (a time and a set of open observers per step) and the view
patterns (a seed per pass in the code) are launched traced; so is the staged
multi-view layout (mvpt.integrators.multiview), whose host-side compaction
reads counts between its kernels.
"""

from __future__ import annotations

import gc
from dataclasses import fields, is_dataclass, replace

import drjit as dr
import mitsuba as mi

from .sobol import index_bits

#: A warning from Dr.Jit after this many recordings of one renderer's chunks
#: (a few are expected: each method, the last chunk's size, each film half).
WARN_AFTER = 16
#: Recordings kept per renderer, the least recently used dropped beyond (memory).
LIMIT = 32


class Traced:
    """Chunk launches traced again every time (``freeze_kernels`` off): the
    same calls as :class:`Launch`, nothing recorded."""

    def __call__(self, trace, ctx, chunk):
        return trace(ctx, chunk)

    def clear(self) -> None:
        pass

    def stats(self) -> None:
        return None


#: The launch of renders that do not freeze, and of the side estimators' own.
traced = Traced()


class Launch:
    """One renderer's frozen chunk launches (``launch(trace, ctx, chunk)``)."""

    def __init__(self) -> None:
        self.frozen = dr.freeze(_run, state_fn=_state, warn_after=WARN_AFTER, limit=LIMIT)
        #: Launches replayed or recorded (the stats' ``frozen`` entry).
        self.launches = 0

    def __call__(self, trace, ctx, chunk):
        if chunk.step is not None or chunk.patterns is not None:
            return trace(ctx, chunk)
        self.launches += 1
        samples = chunk.samples
        if samples.vertex_seed is not None:
            # (The bound the Sobol loop runs to: the code's, not the pass's.)
            bits = index_bits(samples.index_bits)
            seed = dr.opaque(mi.UInt32, samples.vertex_seed)
            samples = replace(samples, vertex_seed=seed, index_bits=bits)
        # (The lane count stays out of the key: a trace reads widths from its arrays.)
        samples = replace(samples, count=None)
        chunk = replace(chunk, seed=dr.opaque(mi.UInt32, chunk.seed), samples=samples)
        # (The host-side fields stay out: counters, the staged layout's state.)
        ctx = replace(ctx, stats={}, failing_pairs=1.0, launch=None)
        # No garbage collection while recording: another renderer's recordings
        # freed then abort Dr.Jit.
        collecting = gc.isenabled()
        gc.disable()
        try:
            return self.frozen(trace, ctx, chunk)
        finally:
            if collecting:
                gc.enable()

    @property
    def recordings(self) -> int:
        return self.frozen.n_recordings

    def clear(self) -> None:
        """Drop every recording (the objects they refer to by identity change)."""
        self.frozen.clear()

    def stats(self) -> dict:
        return {"launches": self.launches, "recordings": self.recordings}


def _run(trace, ctx, chunk):
    return trace(ctx, chunk)


def _state(trace, ctx, chunk):
    leaves = jit_leaves((ctx, chunk))
    # Literals (a film just zeroed) in memory: the key is then their layout, not their value.
    dr.make_opaque(*leaves)
    # (The stratified samplers bake their sample count into the code; the
    # traversal does not see it.  The independent one's count is not in its code.)
    name = chunk.sampler.class_name()
    count = None if name == "IndependentSampler" else chunk.sampler.sample_count()
    # (The film's Expand scatters hold a copy per thread: mvpt.film._reduce_mode.)
    return leaves, name, count, dr.thread_count()


def jit_leaves(root) -> list:
    """Every Dr.Jit array reachable from ``root`` through containers, dataclasses
    and mvpt's own objects (their ``__dict__``), once each: inputs of a frozen
    function that it does not find by itself in plain Python objects."""
    out, seen = [], set()

    def visit(x) -> None:
        if x is None or isinstance(x, (bool, int, float, str)) or id(x) in seen:
            return
        seen.add(id(x))
        if dr.is_array_v(x):
            out.append(x)
        elif isinstance(x, (list, tuple)):
            for v in x:
                visit(v)
        elif isinstance(x, dict):
            for v in x.values():
                visit(v)
        elif is_dataclass(x):
            for f in fields(x):
                visit(getattr(x, f.name))
        elif type(x).__module__.startswith("mvpt.") and hasattr(x, "__dict__"):
            for v in vars(x).values():
                visit(v)

    visit(root)
    return out
