#!/usr/bin/env bash
# Idempotent set-up for mvpt on Debian 12 (or similar): a system libLLVM >= 16 for
# Dr.Jit's LLVM backend, a .venv made with Python 3.11, and `pip install -e '.[dev]'`
# (re-run only when pyproject.toml is newer than the stamp file).  Safe to run twice.
set -euo pipefail

cd "$(dirname "${BASH_SOURCE[0]}")/.."
VENV=.venv
STAMP="$VENV/.mvpt-installed"

say() { printf 'setup: %s\n' "$*"; }
die() { printf 'setup: error: %s\n' "$*" >&2; exit 1; }

SUDO=""
if [[ $(id -u) -ne 0 ]] && command -v sudo >/dev/null; then SUDO=sudo; fi

apt_install() {
    command -v apt-get >/dev/null || die "apt-get not found; please install: $*"
    say "installing system packages: $*"
    $SUDO apt-get update -q
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q "$@"
}

# 1. libLLVM >= 16 (Debian 12's default 14/15 crash Dr.Jit 1.5).
have_llvm() {
    compgen -G '/usr/lib/*-linux-gnu/libLLVM-1[6-9]*.so*' \
        || compgen -G '/usr/lib/*-linux-gnu/libLLVM-2*.so*' \
        || compgen -G '/usr/lib/*-linux-gnu/libLLVM.so.1[6-9]*' \
        || compgen -G '/usr/lib/*-linux-gnu/libLLVM.so.2*'
}
if have_llvm >/dev/null; then
    say "libLLVM >= 16 present"
else
    apt_install libllvm19
    have_llvm >/dev/null || die "libllvm19 installed but no libLLVM >= 16 found"
fi

# 2. The virtual environment (Python 3.11).
venv_ok() { [[ -x $VENV/bin/python ]] && "$VENV/bin/python" -m pip --version >/dev/null 2>&1; }
if venv_ok; then
    say "$VENV present ($("$VENV/bin/python" --version))"
else
    if command -v python3.11 >/dev/null; then
        PY=python3.11
    elif command -v python3 >/dev/null; then
        PY=python3
    else
        die "no python3.11 or python3 on PATH"
    fi
    "$PY" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' \
        || die "$PY is $("$PY" --version 2>&1); mvpt needs Python 3.11"
    rm -rf "$VENV"
    say "creating $VENV with $PY"
    if ! "$PY" -m venv "$VENV"; then
        # Debian ships venv/ensurepip separately, in python3-venv.
        rm -rf "$VENV"
        apt_install python3-venv
        "$PY" -m venv "$VENV"
    fi
    rm -f "$STAMP"
fi

# 3. The package and its dev tools, re-installed when pyproject.toml changes.
if [[ -f $STAMP && $STAMP -nt pyproject.toml && -x $VENV/bin/mvpt ]]; then
    say "mvpt installed (pyproject.toml unchanged)"
else
    say "pip install -e '.[dev]'"
    "$VENV/bin/python" -m pip install -e '.[dev]'
    touch "$STAMP"
fi

# 4. Chromium (Debian's package), for the headless-browser tests of the report that
#    `mvpt compare` writes; without it those tests are skipped, so a failed install warns only.
if command -v chromium >/dev/null; then
    say "chromium present"
else
    ( apt_install chromium ) || say "warning: could not install chromium; the report's browser tests will be skipped"
fi
