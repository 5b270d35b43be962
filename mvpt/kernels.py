"""Kernel compile time, read from Dr.Jit's kernel history (its one reader here).

:func:`kernel_log` turns the history on inside a block and hands the kernels
launched there to a :class:`KernelLog`.  Logs nest: reading the history clears
it, so every read (:func:`flush`) gives the kernels to all open logs at once,
and an inner block's kernels are also its outer blocks' (a test's log around a
render, the render's own log around each pass).

Execution time (``KernelLog.execution_seconds``) is the kernels' own running
time.  Compile time (:func:`compile_ms`) counts, per kernel that was not already in
Dr.Jit's in-memory cache, its code generation and its backend time (LLVM or
CUDA compiling it, or reading it back from the on-disk cache).  Tracing (the
Python that builds the kernels' graphs) is not in it: it runs again every
pass, cached or not, and is render time.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

#: The logs open now, outermost first.
_open: list[KernelLog] = []


def in_memory(entry: dict) -> bool:
    """Whether a kernel-history entry's kernel was in Dr.Jit's in-memory cache."""
    return bool(entry.get("cache_hit")) and not entry.get("cache_disk")


def compile_ms(entry: dict) -> float:
    """Milliseconds spent compiling one kernel-history entry (0 for an in-memory hit)."""
    if in_memory(entry):
        return 0.0
    return float(entry.get("codegen_time", 0.0)) + float(entry.get("backend_time", 0.0))


@dataclass(eq=False)  # logs are told apart by identity (_open.remove)
class KernelLog:
    """The JIT kernels launched inside a :func:`kernel_log` block."""

    #: Whether entries keep their IR (``entry["ir"]``, a string); off, it is dropped.
    keep_ir: bool = False
    entries: list[dict] = field(default_factory=list)
    #: Seconds spent compiling them (:func:`compile_ms`).
    compile_seconds: float = 0.0
    #: Seconds they ran (Dr.Jit's ``execution_time``): a pass's work without its
    #: tracing, launching and compiling (mvpt.integrators.choice).
    execution_seconds: float = 0.0

    def add(self, history: list[dict]) -> None:
        for entry in history:
            entry = dict(entry)
            if self.keep_ir and "ir" in entry:
                entry["ir"] = entry["ir"].getvalue()
            else:
                entry.pop("ir", None)
            self.entries.append(entry)
            self.compile_seconds += compile_ms(entry) / 1000.0
            self.execution_seconds += float(entry.get("execution_time", 0.0)) / 1000.0

    @property
    def compiled(self) -> list[dict]:
        """The entries that were compiled or read from disk (not in-memory hits)."""
        return [e for e in self.entries if not in_memory(e)]


def flush() -> None:
    """Give the kernels launched since the last read to every open log."""
    if not _open:
        return
    import drjit as dr

    history = dr.kernel_history([dr.KernelType.JIT])
    for log in _open:
        log.add(history)


@contextmanager
def kernel_log(keep_ir: bool = False) -> Iterator[KernelLog]:
    """The kernels launched inside the block (the history on while it runs).

    Kernels are launched when their results are evaluated: evaluate (``dr.eval``)
    before the block ends what it should count."""
    import drjit as dr

    flush()  # what came before belongs to the outer logs only
    log = KernelLog(keep_ir)
    was_on = dr.flag(dr.JitFlag.KernelHistory)
    if not was_on:
        dr.kernel_history_clear()
        dr.set_flag(dr.JitFlag.KernelHistory, True)
    _open.append(log)
    try:
        yield log
    finally:
        flush()
        _open.remove(log)
        if not was_on:
            dr.set_flag(dr.JitFlag.KernelHistory, False)
