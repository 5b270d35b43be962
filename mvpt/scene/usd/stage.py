"""Opening a USD stage: one-line errors, USD's warnings, time, transforms.

* :func:`open_stage` opens a ``.usd/.usda/.usdc/.usdz`` file with ``usd-core``
  (``pxr``); a malformed or truncated file, or a layer it references that does
  not exist, is one :class:`~mvpt.errors.MvptError` line naming the file.
* :class:`Diagnostics` keeps USD's own warnings off stderr, to be said as
  fallback lines (:class:`mvpt.scene.importing.Fallbacks`).
* :class:`Clock`: USD time codes and mvpt's seconds (t = timeCode /
  timeCodesPerSecond), the rest time the scene is built at (the stage's start
  time code), and local-to-world matrices at a time (column vectors).

Prim paths become Mitsuba ids by :meth:`mvpt.scene.importing.Names.path`
(``/World/Box`` -> ``World-Box``).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ...errors import MvptError

if TYPE_CHECKING:  # pragma: no cover
    from pxr import Usd

#: File suffixes read as USD stages.
USD_SUFFIXES = (".usd", ".usda", ".usdc", ".usdz")


class Diagnostics:
    """USD's own warnings while it lives, kept off stderr: :meth:`lines` to say them."""

    def __init__(self):
        from pxr import UsdUtils

        self._delegate = UsdUtils.CoalescingDiagnosticDelegate()

    def lines(self) -> list[str]:
        """The warnings so far, one line each (without pxr's stage pointers)."""
        out = []
        for d in self._delegate.TakeUncoalescedDiagnostics():
            text = re.sub(r"\s*\(instantiating stage on stage [^)]*\)", "", d.commentary)
            out.append(" ".join(text.split()))
        return out


def open_stage(path: Path) -> Usd.Stage:
    """The stage of ``path``, everything loaded.

    Raises one-line MvptErrors: a parse error (``FILE:LINE: parse error ...``), a
    file that is not a USD layer, a referenced layer or sublayer that is missing.
    """
    from pxr import Tf, Usd

    try:
        stage = Usd.Stage.Open(str(path), Usd.Stage.LoadAll)
    except Tf.ErrorException as exc:
        raise open_error(path, str(exc)) from None
    if stage is None:  # pragma: no cover - Open raises instead
        raise MvptError("cannot open the file as a USD stage", source=str(path))
    for err in stage.GetCompositionErrors():
        text = str(err)
        if m := re.search(
            r"Could not open asset @([^@]+)@ for (\w+) introduced by @([^@]+)@<([^>]*)>", text
        ):
            asset, arc, layer, prim = m.groups()
            raise MvptError(
                f"the {arc} of prim <{prim}> names @{asset}@, which does not exist "
                f"(relative paths resolve from the folder of {Path(layer).name})",
                source=_layer_file(layer, path),
            )
        if m := re.search(r"Could not load sublayer @([^@]+)@ of layer @([^@]+)@", text):
            asset, layer = m.groups()
            raise MvptError(
                f"sublayer @{asset}@ does not exist (relative paths resolve from the "
                f"folder of {Path(layer).name})",
                source=_layer_file(layer, path),
            )
    return stage


_NAMESPACE = r"\b\w+(?:::\w+)*::(\w+)"
#: The text parser's rules in its messages, as what was expected.
_EXPECTED = {"ListValueClose": "']'", "TupleValueClose": "')'", "DictionaryClose": "'}'"}


def open_error(path: Path, text: str) -> MvptError:
    """One line for the exception text of ``Usd.Stage.Open`` (Tf's nested errors)."""
    text = " ".join(text.split())
    # Tf errors read "Error in 'FUNC' at line N in file SRC : 'MESSAGE'"; keep the messages.
    messages = re.findall(r"in file \S+ : '(.*?)'(?= Error in |$)", text) or [text]
    first = messages[0]
    if m := re.match(r"(?P<file>/[^:]+):(?P<line>\d+):(?P<col>\d+): (?P<why>.*)", first):
        why = re.sub(_NAMESPACE, r"\1", m["why"]).strip()  # pxr's C++ namespaces dropped
        for rule, wanted in _EXPECTED.items():
            why = why.replace(f"parse error matching {rule}", f"expected {wanted}")
        why = why.replace("at ''", "at the end of the file")
        return MvptError(
            f"USD parse error: {why} (column {m['col']})", source=f"{m['file']}:{m['line']}"
        )
    if not path.stat().st_size:
        return MvptError("the file is empty; it is no USD layer", source=str(path))
    if any("Failed to open layer" in msg for msg in messages):
        detail = [msg for msg in messages if "Failed to open layer" not in msg]
        why = re.sub(_NAMESPACE, r"\1", detail[0]).strip() if detail else ""
        return MvptError(
            "cannot read the file as a USD layer (truncated, or not "
            f"{path.suffix.lstrip('.') or 'USD'}){': ' + why if why else ''}",
            source=str(path),
        )
    return MvptError(first, source=str(path))


def _layer_file(layer: str, root: Path) -> str:
    """A layer identifier as a file path (the root layer's absolute path)."""
    p = Path(layer)
    return str(root if p.name == root.name and not p.is_absolute() else p)


class Clock:
    """The stage's time: time codes <-> seconds, the rest time, matrices at a time.

    mvpt's time is seconds: t = timeCode / timeCodesPerSecond (time code 0 at
    t = 0).  The scene is built at the *rest* time code, the stage's
    startTimeCode (0 where none is authored).
    """

    def __init__(self, stage: Usd.Stage):
        from pxr import Usd, UsdGeom

        self.stage = stage
        self.per_second = float(stage.GetTimeCodesPerSecond()) or 24.0
        self.rest_code = float(stage.GetStartTimeCode())
        self.range_codes = (
            (float(stage.GetStartTimeCode()), float(stage.GetEndTimeCode()))
            if stage.HasAuthoredTimeCodeRange()
            else None
        )
        self._cache = UsdGeom.XformCache(Usd.TimeCode(self.rest_code))
        self._code = self.rest_code

    @property
    def rest_seconds(self) -> float:
        return self.rest_code / self.per_second

    def seconds(self, code: float) -> float:
        return float(code) / self.per_second

    def code(self, seconds: float):
        from pxr import Usd

        return Usd.TimeCode(float(seconds) * self.per_second)

    def world(self, prim: Usd.Prim, code: float | None = None) -> np.ndarray:
        """4x4 local-to-world of ``prim`` at time ``code`` (rest by default), for
        column vectors (USD's matrices act on row vectors: transposed)."""
        from pxr import Usd

        code = self.rest_code if code is None else float(code)
        if code != self._code:
            self._cache.SetTime(Usd.TimeCode(code))
            self._code = code
        return np.array(self._cache.GetLocalToWorldTransform(prim), dtype=np.float64).T

    def world_at(self, prim: Usd.Prim, seconds: float) -> np.ndarray:
        return self.world(prim, float(seconds) * self.per_second)

    def xform_codes(self, prim: Usd.Prim) -> list[float] | None:
        """The time codes at which ``prim``'s local-to-world may change (the union
        of the xformOp samples along its parent chain, with the stage's range),
        or None when it is constant."""
        from pxr import UsdGeom

        codes: set[float] = set()
        varying = False
        p = prim
        while p and not p.IsPseudoRoot():
            if p.IsA(UsdGeom.Xformable):
                xf = UsdGeom.Xformable(p)
                if xf.TransformMightBeTimeVarying():
                    varying = True
                    codes.update(float(c) for c in xf.GetTimeSamples())
                if xf.GetResetXformStack():
                    break
            p = p.GetParent()
        return self.key_codes(codes) if varying else None

    def key_codes(self, codes) -> list[float]:
        """Sorted key time codes with the stage's authored start and end added."""
        codes = set(codes)
        if self.range_codes:
            codes.update(self.range_codes)
        if not codes:
            codes = {self.rest_code}
        return sorted(codes)
