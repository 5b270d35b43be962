"""A pass's sums on their way from a worker to the driver.

A pass fills one half film: the other half's arrays are zeros, and a
uniform pass's samples per pixel are one number.  Arrays whose values are
all equal travel as that value (and their dtype and shape) and are made
again at the driver, so a pass's result is a quarter to two fifths smaller
than its PassSums (docs/workers.md); the rest travels as it is.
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
