"""A pass's sums on their way from a worker to the driver, and an adaptive
pass's sample map on its way to the worker.

A pass fills one half film: the other half's arrays are zeros, and a
uniform pass's samples per pixel are one number.  Arrays whose values are
all equal travel as that value (and their dtype and shape) and are made
again at the driver, so a pass's result is a quarter to two fifths smaller
than its PassSums (docs/workers.md); the rest travels as it is.  An adaptive
pass's map and counters (:class:`MapPayload`) travel the same way (the
counters after the pilots are one value).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..integrators.sums import PassSums


@dataclass(frozen=True)
class Constant:
    """An array of one value."""

    value: object
    dtype: str
    shape: tuple[int, ...]

    def array(self) -> np.ndarray:
        return np.full(self.shape, self.value, dtype=self.dtype)


def compact(a: np.ndarray) -> Constant | np.ndarray:
    """``a`` as one value where all its values are equal, else as it is."""
    return _constant(a) or a


def expanded(a: Constant | np.ndarray) -> np.ndarray:
    return a.array() if isinstance(a, Constant) else a


def _constant(a: np.ndarray) -> Constant | None:
    if a.size == 0:
        return None
    first = a.flat[0]
    if not (a == first).all():  # (NaN never equals itself: sent as it is)
        return None
    return Constant(first.item(), str(a.dtype), tuple(a.shape))


@dataclass(frozen=True)
class InTransit:
    """PassSums with its constant arrays as :class:`Constant`."""

    sums: PassSums
    constants: dict

    @property
    def nbytes(self) -> int:
        """Bytes of the arrays sent (the PassSums' nbytes less the constants')."""
        return self.sums.nbytes

    @staticmethod
    def of(sums: PassSums) -> InTransit:
        constants = {k: c for k, a in sums.arrays.items() if (c := _constant(a)) is not None}
        arrays = {k: a for k, a in sums.arrays.items() if k not in constants}
        return InTransit(replace(sums, arrays=arrays), constants)

    def unpacked(self) -> PassSums:
        arrays = {**self.sums.arrays, **{k: c.array() for k, c in self.constants.items()}}
        return replace(self.sums, arrays=arrays)


@dataclass(frozen=True)
class MapPayload:
    """What an adaptive pass after the pilots takes from the driver: the spp
    of the passes before it, its sample map (native samples per global pixel)
    and its half's per-pixel film-sequence counters (Renderer.adaptive_map)."""

    before: list[int]
    counts: Constant | np.ndarray
    counters: Constant | np.ndarray

    @staticmethod
    def of(before: list[int], adaptive_map: tuple[np.ndarray, np.ndarray]) -> MapPayload:
        counts, counters = adaptive_map
        return MapPayload(list(before), compact(counts), compact(counters))

    def adaptive_map(self) -> tuple[np.ndarray, np.ndarray]:
        return expanded(self.counts), expanded(self.counters)
