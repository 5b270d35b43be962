"""NumPy arrays handed to Dr.Jit kernels, always in 64-byte-aligned memory.

On the LLVM backend a Dr.Jit array made from a NumPy array shares NumPy's
memory, and the kernels that read it are compiled for that memory's
alignment (an aligned vector load, a packet gather, or their unaligned
forms).  NumPy's allocator aligns to 16 bytes or less, so the same code
became two kernels, one compiled whenever an allocation landed the other
way, inside a time budget too.  Every array that a kernel reads goes
through :func:`jit_array`.
"""

from __future__ import annotations

import drjit as dr
import numpy as np

ALIGNMENT = 64

_DTYPES = {
    dr.VarType.Float32: np.float32,
    dr.VarType.UInt32: np.uint32,
    dr.VarType.Int32: np.int32,
    dr.VarType.UInt64: np.uint64,
    dr.VarType.Bool: np.bool_,
}


def aligned_copy(values, dtype) -> np.ndarray:
    """A C-contiguous copy of ``values`` as ``dtype`` whose data starts on an
    ALIGNMENT-byte boundary."""
    values = np.asarray(values, dtype=dtype)
    buffer = np.empty(values.nbytes + ALIGNMENT, dtype=np.uint8)
    start = (-buffer.ctypes.data) % ALIGNMENT
    out = buffer[start : start + values.nbytes].view(dtype).reshape(values.shape)
    out[...] = values
    return out


def jit_array(tp, values):
    """The flat Dr.Jit array of type ``tp`` (mi.Float, mi.UInt32, ...) holding
    ``values`` (flattened), in aligned memory of its own: a copy, so later
    changes to ``values`` do not reach it either."""
    dtype = _DTYPES[dr.type_v(tp)]
    return tp(aligned_copy(np.ravel(values), dtype))


def opaque(tp, value):
    """``value`` as an array of type ``tp`` that kernels read from memory: a
    Python number made opaque (one kernel for every value), a Dr.Jit array (a
    frozen launch's seed, mvpt.integrators.frozen) converted."""
    return tp(value) if dr.is_array_v(value) else dr.opaque(tp, value)


def exclusive_sums(tp, counts: np.ndarray):
    """C(p) = sum_{q < p} counts[q] as a Dr.Jit array of type ``tp`` (the first
    lane of each pixel in a map of counts), summed by a kernel: NumPy's cumsum
    over a film-sized map is slow beside the render's kernels (docs/benchmarks.md)."""
    return dr.prefix_sum(jit_array(tp, counts))
