"""Choosing the Dr.Jit backend (LLVM on the CPU, CUDA on an NVIDIA GPU).

Dr.Jit's LLVM backend loads a system libLLVM at run time.  Debian 12's default
LLVM 14 and 15 crash it ("Cannot select ... fminimum"), so before Mitsuba or
Dr.Jit is imported we look for a newer one (newest first) and point
``DRJIT_LIBLLVM_PATH`` at it.  Where none is installed we stop with one line
that names the package to install.

Call :func:`set_backend` once, before any other mvpt module touches Mitsuba.
"""

from __future__ import annotations

import contextlib
import glob
import os
import re
import sys

from .errors import MvptError

#: Oldest LLVM major version known to work with Dr.Jit 1.5 here.
MIN_LLVM_MAJOR = 16

LLVM_SEARCH_GLOBS = (
    "/usr/lib/x86_64-linux-gnu/libLLVM*.so*",
    "/usr/lib/aarch64-linux-gnu/libLLVM*.so*",
    "/usr/lib/llvm-*/lib/libLLVM*.so*",
    "/usr/lib64/libLLVM*.so*",
    "/usr/local/lib/libLLVM*.so*",
    "/opt/homebrew/opt/llvm/lib/libLLVM*.dylib",
)

INSTALL_HINT = "apt-get install libllvm19"

VARIANTS = {"llvm": "llvm_ad_rgb", "cuda": "cuda_ad_rgb"}

_selected: str | None = None


def _llvm_major(path: str) -> int | None:
    """The LLVM major version encoded in a library file name, or None."""
    name = os.path.basename(path)
    m = re.search(r"libLLVM[-.]?(\d+)", name)
    if m:
        return int(m.group(1))
    m = re.search(r"llvm-(\d+)", path)
    return int(m.group(1)) if m else None


def find_libllvm() -> str | None:
    """Newest installed libLLVM with major version >= MIN_LLVM_MAJOR, or None."""
    found: dict[str, int] = {}
    for pattern in LLVM_SEARCH_GLOBS:
        for path in glob.glob(pattern):
            major = _llvm_major(path)
            if major is not None and major >= MIN_LLVM_MAJOR and os.path.isfile(path):
                found[os.path.realpath(path)] = major
    if not found:
        return None
    return max(found, key=lambda p: (found[p], p))


def ensure_libllvm() -> str:
    """Set DRJIT_LIBLLVM_PATH to a working libLLVM (unless the user set one)."""
    current = os.environ.get("DRJIT_LIBLLVM_PATH")
    if current:
        if not os.path.isfile(current):
            raise MvptError(
                f"DRJIT_LIBLLVM_PATH points at {current}, which does not exist; "
                f"unset it or install LLVM with: {INSTALL_HINT}"
            )
        return current
    path = find_libllvm()
    if path is None:
        raise MvptError(
            f"no working libLLVM found (Dr.Jit needs LLVM {MIN_LLVM_MAJOR} or newer; "
            f"Debian 12's LLVM 14/15 crash it). Install one with: {INSTALL_HINT}"
        )
    os.environ["DRJIT_LIBLLVM_PATH"] = path
    return path


def requested_backend(backend: str | None = None) -> str:
    """The backend name asked for: the argument, else $MVPT_BACKEND, else llvm."""
    name = (backend or os.environ.get("MVPT_BACKEND") or "llvm").lower()
    if name not in VARIANTS:
        raise MvptError(f"unknown backend {name!r}; use one of: llvm, cuda", key="backend")
    return name


def set_backend(backend: str | None = None) -> str:
    """Select the Mitsuba variant for ``backend`` ('llvm' or 'cuda'); returns the variant.

    Safe to call more than once with the same backend; switching backends inside
    one process is refused because compiled kernels and scene objects would not
    carry over.
    """
    global _selected
    name = requested_backend(backend)
    variant = VARIANTS[name]
    if _selected is not None:
        if _selected != variant:
            raise MvptError(
                f"backend already set to {_selected} in this process; cannot switch to {variant}",
                key="backend",
            )
        return variant
    if name == "llvm":
        ensure_libllvm()
    import drjit as dr
    import mitsuba as mi

    if name == "llvm" and not dr.has_backend(dr.JitBackend.LLVM):
        raise MvptError(
            f"Dr.Jit could not load libLLVM from {os.environ.get('DRJIT_LIBLLVM_PATH')}; "
            f"install a working one with: {INSTALL_HINT}"
        )
    if name == "cuda" and not dr.has_backend(dr.JitBackend.CUDA):
        raise MvptError(
            "--backend cuda needs an NVIDIA GPU with a CUDA driver, and none was found; "
            "use --backend llvm (the default) to render on the CPU",
            key="backend",
        )
    mi.set_variant(variant)
    _selected = variant
    return variant


def current_variant() -> str | None:
    return _selected


@contextlib.contextmanager
def mitsuba_warnings_off():
    """Silence Mitsuba's warnings (e.g. "Sample count rounded up to 35") inside the block.

    For plugins whose adjustments mvpt reads back and reports itself.
    """
    import mitsuba as mi

    level = mi.log_level()
    mi.set_log_level(mi.LogLevel.Error)
    try:
        yield
    finally:
        mi.set_log_level(level)


def _main() -> None:  # pragma: no cover - debugging aid: python -m mvpt.backend
    print(find_libllvm() or "none", file=sys.stdout)


if __name__ == "__main__":  # pragma: no cover
    _main()
