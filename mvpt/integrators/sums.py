"""Pass sums: every running sum of a render, host-side, to merge, save and resume.

A render is a sequence of passes over all views (mvpt.integrators.schedule);
each pass adds into running sums: the two half films (sums of contributions
S, weight sums C, non-finite counts, samples per pixel n), the side
estimators' films and per-pixel film-point counts, the sample map's totals,
the adaptive sampler's per-pixel sequence counters and the additive stats
counters (paths, contributions, seconds per stage, ...).  :class:`PassSums`
holds them as NumPy arrays and numbers, with one :class:`PassRecord` per pass
merged in (its index, spp, seconds, adaptive error estimate).  Merging is an
elementwise sum (:meth:`PassSums.merged`); a pass is never counted twice.
Sharing needs all views in one pass: a pass is never split by view or tile.

The renderer side (mvpt.integrators.renderer.Renderer): ``sums()``,
``zero_sums()``, ``add_sums(s)``, ``render_pass_sums(pass_index, spp,
before=None, adaptive_map=None)``.  A driver that merges worker passes in pass order, adds them
to a renderer and calls ``finish()`` gets the images of one process to float
tolerance (the float32 sums are added in another order); a render resumed
from its sums (the checkpoints, mvpt.checkpoint) equals the uninterrupted
one bit for bit with one thread (docs/checkpoints.md).

Besides the sums, a pass starts where the passes before it ended: its film
points go on along their Sobol sequences (the half film's samples so far),
the side estimators' film points along theirs (their per-pixel counts and
pass counts).  These *cursor* fields are counts (:data:`CURSOR_NAMES`), a
function of the earlier passes' spp alone in spp mode; a worker is given
those spp (``before``).  ``state`` holds what is not a sum but the latest
pass's (time mode's pass size and speeds, the staged layout's compaction
share), taken from the later passes on merging.

Modes covered:

- spp mode, time mode (uniform passes), motion passes (time steps): all of
  it, for resume and for workers.  Time mode's side estimators size their
  share from measured speeds in one process; in ``render_pass_sums`` they use
  the spp-mode counts (a function of the pass's spp), so that the cursor
  before any pass follows from the earlier passes' spp.
- adaptive: resume (the sample map comes from the restored half films) and
  workers: an adaptive pass after the pilots draws from a map of the merged
  halves of every pass before it, so ``render_pass_sums`` takes that map and
  its half's counters (``adaptive_map``, from ``Renderer.adaptive_map`` of the
  renderer holding them); its sums carry the pass's sample counts.
"""

from __future__ import annotations

import hashlib
import json
import os
import uuid
import zipfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import MvptError

#: The manifest of a saved PassSums (and of a checkpoint: mvpt.checkpoint adds its fields).
MANIFEST = "manifest.json"
#: Version of the on-disk layout and of what the sums hold (docs/checkpoints.md):
#: 2 since the paths' films hold the emission seen directly where the
#: seen-emission estimator leaves a pixel to them.
FORMAT = 2
#: Last path component of the cursor fields (see the module docstring).
CURSOR_NAMES = ("spp", "total", "passes", "counters0", "counters1")

Number = int | float


@dataclass(frozen=True)
class PassRecord:
    """One pass merged in: its index, samples per pixel, seconds, and (adaptive
    renders past the pilots) the mean relative error estimate after it."""

    index: int
    spp: int
    seconds: float
    error: float | None = None


@dataclass(frozen=True)
class PassSums:
    """Every running sum of a render (module docstring), keyed by ``part/name``."""

    arrays: Mapping[str, np.ndarray]
    counters: Mapping[str, Number]
    records: tuple[PassRecord, ...] = ()
    state: Mapping[str, Any] = field(default_factory=dict)

    @property
    def passes(self) -> tuple[int, ...]:
        """The pass ids merged in, in order."""
        return tuple(r.index for r in self.records)

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.arrays.values())

    # -- arithmetic -------------------------------------------------------------
    @property
    def layout(self) -> dict[str, tuple[str, tuple[int, ...]]]:
        """Each array's dtype and shape, by name."""
        return {k: (str(a.dtype), tuple(a.shape)) for k, a in self.arrays.items()}

    def merged(self, other: PassSums) -> PassSums:
        """The elementwise sum; the records of both, in pass order; the state of
        the one with the later passes.  Refuses overlapping pass ids."""
        check_layout(self.layout, other.layout)
        overlap = sorted(set(self.passes) & set(other.passes))
        if overlap:
            raise MvptError(
                f"pass{'es' if len(overlap) > 1 else ''} {', '.join(map(str, overlap))} would be"
                " counted twice: merge each pass once"
            )
        arrays = {k: a + other.arrays[k] for k, a in self.arrays.items()}
        counters = dict(self.counters)
        for k, v in other.counters.items():
            counters[k] = counters.get(k, 0) + v
        records = tuple(sorted(self.records + other.records, key=lambda r: r.index))
        later = other if _last(other) > _last(self) else self
        return PassSums(arrays, counters, records, {**self.state, **later.state})

    def cursor(self) -> PassSums:
        """A copy with every field zeroed but the cursor fields (:data:`CURSOR_NAMES`),
        no records: where the next pass's sequences start."""

        def keep(k: str) -> bool:
            return k.rsplit("/", 1)[-1] in CURSOR_NAMES

        arrays = {k: a.copy() if keep(k) else np.zeros_like(a) for k, a in self.arrays.items()}
        counters = {k: v if keep(k) else type(v)(0) for k, v in self.counters.items()}
        return PassSums(arrays, counters, (), dict(self.state))

    def less(self, cursor: PassSums, records: Iterable[PassRecord]) -> PassSums:
        """These sums less ``cursor``'s (exact: the cursor holds integer counts and
        zeros), with ``records``: a pass's own sums from the state after it."""
        check_layout(self.layout, cursor.layout)
        arrays = {k: a - cursor.arrays[k] for k, a in self.arrays.items()}
        counters = {k: v - cursor.counters.get(k, 0) for k, v in self.counters.items()}
        return PassSums(arrays, counters, tuple(records), dict(self.state))

    # -- files --------------------------------------------------------------------
    def save(self, folder: str | Path, extra: Mapping[str, Any] | None = None) -> Path:
        """Write into ``folder`` (created): the arrays as ``sums-ID.npz`` and
        :data:`MANIFEST` (the rest, the data file's size and SHA-256, and
        ``extra``), each written to a temporary name, flushed and renamed, the
        manifest last: at every moment the manifest names a complete data file.
        Older data files are removed after.  OSError (a full disk, no
        permission) is raised as a one-line MvptError; what was there stays."""
        folder = Path(folder)
        name = f"sums-{len(self.records):06d}-{uuid.uuid4().hex[:8]}.npz"
        data = folder / name
        try:
            folder.mkdir(parents=True, exist_ok=True)
            digest, size = _write_atomic(data, lambda f: np.savez(f, **self.arrays))
            manifest = {
                **(extra or {}),
                "format": FORMAT,
                "data": name,
                "data_bytes": size,
                "data_sha256": digest,
                "arrays": {k: [str(a.dtype), list(a.shape)] for k, a in self.arrays.items()},
                "counters": dict(self.counters),
                "records": [r.__dict__ for r in self.records],
                "state": dict(self.state),
            }
            text = json.dumps(manifest, indent=1, allow_nan=False).encode()
            _write_atomic(folder / MANIFEST, lambda f: f.write(text))
        except OSError as e:
            _remove(data)
            raise MvptError(f"cannot write {folder}: {e.strerror or e}") from None
        for old in folder.glob("sums-*.npz"):
            if old.name != name:
                _remove(old)
        return folder / MANIFEST

    @staticmethod
    def read_manifest(folder: str | Path) -> dict:
        """The manifest of ``folder``; one-line MvptError where it is missing or damaged."""
        path = Path(folder) / MANIFEST
        try:
            text = path.read_bytes()
        except FileNotFoundError:
            raise MvptError(f"{path} does not exist: not a checkpoint folder") from None
        except OSError as e:
            raise MvptError(f"cannot read {path}: {e.strerror or e}") from None
        try:
            manifest = json.loads(text)
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise MvptError(f"{path} is damaged (truncated or not JSON)") from None
        if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
            raise MvptError(f"{path} is not a checkpoint manifest of format {FORMAT}")
        return manifest

    @staticmethod
    def load(folder: str | Path) -> PassSums:
        """The sums saved in ``folder``: the data file's size and checksum checked
        (a truncated or altered file is a one-line MvptError)."""
        manifest = PassSums.read_manifest(folder)
        path = Path(folder) / str(manifest.get("data"))
        try:
            raw = path.read_bytes()
        except OSError as e:
            raise MvptError(f"cannot read {path}: {e.strerror or e}") from None
        if len(raw) != manifest["data_bytes"]:
            raise MvptError(
                f"{path} is truncated ({len(raw)} of {manifest['data_bytes']} bytes)"
            ) from None
        if hashlib.sha256(raw).hexdigest() != manifest["data_sha256"]:
            raise MvptError(f"{path} is damaged (its SHA-256 differs from the manifest's)")
        try:
            with np.load(path, allow_pickle=False) as npz:
                arrays = {k: npz[k] for k in npz.files}
        except (OSError, ValueError, zipfile.BadZipFile) as e:
            raise MvptError(f"{path} is damaged ({e})") from None
        for k, (dtype, shape) in manifest["arrays"].items():
            a = arrays.get(k)
            if a is None or str(a.dtype) != dtype or list(a.shape) != shape:
                raise MvptError(f"{path} is damaged (array {k} missing or reshaped)")
        records = tuple(PassRecord(**r) for r in manifest["records"])
        return PassSums(arrays, manifest["counters"], records, manifest["state"])


def check_layout(mine: dict, theirs: dict, what: str = "pass sums") -> None:
    """Refuse sums of another layout (other views, film sizes, bins, side estimators)."""
    if mine == theirs:
        return
    diff = sorted(set(mine) ^ set(theirs))
    if not diff:
        k = next(k for k in mine if mine[k] != theirs[k])
        raise MvptError(
            f"{what} of another render layout ({k}: {theirs[k][0]}{list(theirs[k][1])} against"
            f" {mine[k][0]}{list(mine[k][1])})"
        )
    raise MvptError(f"{what} of another render layout (they differ in {', '.join(diff)})")


def _last(s: PassSums) -> int:
    return max(s.passes, default=-1)


def _write_atomic(path: Path, write) -> tuple[str, int]:
    """``write(file)`` into a temporary name beside ``path``, flushed to disk and
    renamed to ``path``; returns the file's SHA-256 and size."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        raw = tmp.read_bytes()
        os.replace(tmp, path)
    except BaseException:
        _remove(tmp)
        raise
    return hashlib.sha256(raw).hexdigest(), len(raw)


def _remove(path: Path) -> None:
    try:
        path.unlink()
    except OSError:
        pass


# -- stats counters --------------------------------------------------------------
#: Numeric stats entries that are not sums over the passes.
NOT_SUMS = ("passes",)
#: Stats tables whose entries are sums (multi-view stage seconds).
SUM_TABLES = ("seconds_split",)


def stats_counters(stats: Mapping[str, Any]) -> dict[str, Number]:
    """The additive counters of a stats dict, flattened (``table/key`` for SUM_TABLES)."""
    out: dict[str, Number] = {}
    for k, v in stats.items():
        if k in NOT_SUMS or isinstance(v, bool):
            continue
        if isinstance(v, int | float):
            out[k] = v
        elif k in SUM_TABLES and isinstance(v, dict):
            out.update({f"{k}/{kk}": vv for kk, vv in v.items()})
    return out


def add_stats(stats: dict, counters: Mapping[str, Number], scale: int = 1) -> None:
    """Add ``counters`` (:func:`stats_counters`) into ``stats``; ``scale`` 0: zero them."""
    for k, v in counters.items():
        table, _, key = k.rpartition("/")
        target = stats.setdefault(table, {}) if table else stats
        target[key] = (target.get(key, 0) + v) if scale else type(v)(0)


def section(sums: PassSums, prefix: str) -> tuple[dict, dict, dict]:
    """The arrays, counters and state under ``prefix/``, prefix stripped."""
    p = prefix + "/"

    def strip(d: Mapping) -> dict:
        return {k[len(p) :]: v for k, v in d.items() if k.startswith(p)}

    return strip(sums.arrays), strip(sums.counters), strip(sums.state)


def prefixed(prefix: str, d: Mapping[str, Any]) -> dict[str, Any]:
    return {f"{prefix}/{k}": v for k, v in d.items()}
