#!/usr/bin/env bash
# pytest for `make test`.  With no arguments: the tests marked `timing` (they
# measure seconds or start processes) alone, then the rest in
# $MVPT_TEST_WORKERS pytest-xdist workers (default 2; 1 runs them in this
# process), whole files per worker so that a file's scenes and kernels stay
# in one process.  With arguments: one plain pytest run with them.
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
PYTEST=.venv/bin/pytest

if [[ $# -gt 0 ]]; then
    exec "$PYTEST" -q "$@"
fi

workers=${MVPT_TEST_WORKERS:-2}
[[ $workers =~ ^[1-9][0-9]*$ ]] || { echo "test.sh: MVPT_TEST_WORKERS=$workers is not a count" >&2; exit 2; }

"$PYTEST" -q -m timing
timing=$?
if [[ $workers -gt 1 ]]; then
    "$PYTEST" -q -m "not timing" -n "$workers" --dist loadfile
else
    "$PYTEST" -q -m "not timing"
fi
rest=$?
echo "test.sh: timing tests exit $timing, the others ($workers workers) exit $rest"
[[ $timing -eq 0 && $rest -eq 0 ]]
