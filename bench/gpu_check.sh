#!/usr/bin/env bash
# The GPU path, checked in one go (issue 27): on a machine with an NVIDIA GPU,
#   1. set up (scripts/setup.sh, idempotent: what `make setup` runs),
#   2. the statistical (unbiasedness) tests on the cuda_ad_rgb variant (MVPT_BACKEND=cuda),
#   3. the speed benchmark (bench/bench_speed.py) on both backends,
#   4. one equal-time comparison (mvpt compare: cornell-box, grid:3x3, 128x128, 20 s
#      per method) on CUDA,
# each under `timeout`, all within --budget seconds (default 600), and write one
# results file: bench/results/gpu-check.json and .md (bench/gpu_check_report.py).
#
# Without a usable GPU (no nvidia-smi, or Mitsuba's cuda variant does not
# initialise) the CUDA steps are skipped, with a line saying so, and the LLVM
# steps run in a reduced, fast form, so that the script is exercised everywhere
# (tests/test_gpu_check.py).  --quick gives every step its reduced form.
#
#   bench/gpu_check.sh                       # the check; results in bench/results/
#   bench/gpu_check.sh --quick --no-setup    # a smoke test (seconds)
#   bench/gpu_check.sh --dry-run             # what would run, with its time limits
set -uo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT"

usage() {
    cat <<'EOF'
usage: bench/gpu_check.sh [options]
  --quick           every step in its reduced form (also the case without a GPU)
  --no-cuda         skip the CUDA steps as if there were no GPU
  --no-setup        do not run scripts/setup.sh
  --dry-run         print the steps and their time limits; run and write nothing
  --budget S        seconds for everything (default 600)
  --python PATH     the Python to use (default .venv/bin/python)
  --out-dir DIR     where gpu-check.json and .md go (default bench/results)
  --work-dir DIR    logs and each step's own outputs (default bench/cache/gpu-check)
EOF
}

QUICK=0 NO_CUDA=0 SETUP=1 DRY_RUN=0 BUDGET=600
PY=.venv/bin/python OUT_DIR=bench/results WORK=bench/cache/gpu-check
while (($#)); do
    case $1 in
        --quick) QUICK=1 ;;
        --no-cuda) NO_CUDA=1 ;;
        --no-setup) SETUP=0 ;;
        --dry-run) DRY_RUN=1 ;;
        --budget) BUDGET=$2; shift ;;
        --python) PY=$2; shift ;;
        --out-dir) OUT_DIR=$2; shift ;;
        --work-dir) WORK=$2; shift ;;
        -h | --help) usage; exit 0 ;;
        *) usage >&2; exit 2 ;;
    esac
    shift
done

say() { printf 'gpu_check: %s\n' "$*"; }
# This checkout's mvpt, whatever the venv's editable install points at.
export PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}"
DEADLINE=$((SECONDS + BUDGET))
RESERVE=15 # seconds kept for the report
STEPS=""
if ((!DRY_RUN)); then
    mkdir -p "$WORK" "$OUT_DIR"
    STEPS="$WORK/steps.tsv"
    : >"$STEPS"
fi

record() { # name backend status seconds rc timeout note command
    [[ -n $STEPS ]] && printf '%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\n' "$@" >>"$STEPS"
    return 0
}

# run_step NAME BACKEND LIMIT COMMAND...: COMMAND under `timeout`, at most LIMIT
# seconds and no longer than the budget leaves; its output in WORK/NAME.log.
FAILED=0
run_step() {
    local name=$1 backend=$2 limit=$3
    shift 3
    local left=$((DEADLINE - SECONDS - RESERVE)) cmd
    local t=$((limit < left ? limit : left))
    cmd=$(printf '%q ' "$@")
    if ((t < 5)); then
        say "$name: skipped, the budget is spent"
        record "$name" "$backend" skipped 0 - "$t" "budget spent" "$cmd"
        return 0
    fi
    if ((DRY_RUN)); then
        say "$name (timeout ${t} s): $cmd"
        return 0
    fi
    say "$name (timeout ${t} s): $cmd"
    local log="$WORK/$name.log" start=$SECONDS rc status
    timeout --kill-after=10 "$t" "$@" >"$log" 2>&1
    rc=$?
    case $rc in
        0) status=ok ;;
        124 | 137) status=timeout ;;
        *) status=failed ;;
    esac
    [[ $status == ok ]] || FAILED=1
    say "$name: $status after $((SECONDS - start)) s (log: $log)"
    [[ $status == ok ]] || tail -n 5 "$log" | sed 's/^/    /'
    record "$name" "$backend" "$status" "$((SECONDS - start))" "$rc" "$t" "" "$cmd"
}

skip_step() { # name backend reason
    say "$1: skipped ($3)"
    record "$1" "$2" skipped 0 - 0 "$3" ""
}

# 1. Set-up.
if ((SETUP)); then
    run_step setup - 300 scripts/setup.sh
else
    say "setup: not run (--no-setup)"
fi
if ((!DRY_RUN)) && ! "$PY" -c 'import mvpt' >/dev/null 2>&1; then
    say "error: $PY cannot import mvpt; run make setup (or give --python)"
    exit 1
fi

# 2. Is there a GPU Mitsuba can use?
CUDA=0 GPU="" CUDA_REASON=""
if ((NO_CUDA)); then
    CUDA_REASON="--no-cuda"
elif ! command -v nvidia-smi >/dev/null; then
    CUDA_REASON="no nvidia-smi on PATH"
elif ! GPU=$(timeout 30 nvidia-smi --query-gpu=name,driver_version,memory.total \
    --format=csv,noheader 2>&1 | head -n 1) || [[ -z $GPU ]]; then
    CUDA_REASON="nvidia-smi failed: $GPU"
    GPU=""
elif ! out=$(timeout 120 "$PY" -c \
    'from mvpt.backend import set_backend; print(set_backend("cuda"))' 2>&1); then
    CUDA_REASON="Mitsuba's cuda variant did not initialise: $(tail -n 1 <<<"$out")"
else
    CUDA=1
fi
if ((CUDA)); then
    say "GPU: $GPU (cuda_ad_rgb initialises)"
    MAIN=cuda
else
    say "no usable NVIDIA GPU ($CUDA_REASON): CUDA steps skipped, LLVM steps reduced"
    MAIN=llvm
    QUICK=1
fi

# 3. The steps: full on a GPU; reduced with --quick or without one.
if ((QUICK)); then
    STAT_TESTS=("tests/test_multiview.py::test_unbiased_in_stages[cornell-box-stereo:0.065-32]")
    SPEED_ARGS=(--repeats 1 --resolution 32 --spp 4 --rig stereo:0.065)
    COMPARE_ARGS=(--rig stereo:0.065 --resolution 16x16 --time 1 --reference-spp 16)
    STAT_LIMIT=120 SPEED_LIMIT=60 COMPARE_LIMIT=90
else
    STAT_TESTS=(-k "unbiased or detected" tests/test_multiview.py tests/test_adaptive.py
        tests/test_motion.py tests/test_control_variate.py)
    SPEED_ARGS=(--repeats 2)
    COMPARE_ARGS=(--rig grid:3x3:0.05 --resolution 128x128 --time 20 --reference-factor 3)
    STAT_LIMIT=200 SPEED_LIMIT=90 COMPARE_LIMIT=180
fi

run_step "stats-$MAIN" "$MAIN" "$STAT_LIMIT" env MVPT_BACKEND="$MAIN" \
    "$PY" -m pytest -q -p no:cacheprovider "${STAT_TESTS[@]}"
((CUDA)) || skip_step stats-cuda cuda "$CUDA_REASON"
for backend in llvm cuda; do
    if [[ $backend == cuda ]] && ((!CUDA)); then
        skip_step speed-cuda cuda "$CUDA_REASON"
        continue
    fi
    limit=$SPEED_LIMIT
    [[ $backend == cuda ]] && limit=$((SPEED_LIMIT * 4 / 5))
    run_step "speed-$backend" "$backend" "$limit" "$PY" bench/bench_speed.py \
        --backend "$backend" "${SPEED_ARGS[@]}" --out-dir "$WORK/speed-$backend"
done
run_step "compare-$MAIN" "$MAIN" "$COMPARE_LIMIT" "$PY" -m mvpt --backend "$MAIN" compare \
    --scene cornell-box "${COMPARE_ARGS[@]}" --no-curves --no-cache --quiet \
    --out "$WORK/compare-$MAIN"
((CUDA)) || skip_step compare-cuda cuda "$CUDA_REASON"

# 4. The results file.
((DRY_RUN)) && exit 0
MODE=full
((QUICK)) && MODE=reduced
if ! "$PY" bench/gpu_check_report.py --work-dir "$WORK" --out-dir "$OUT_DIR" --mode "$MODE" \
    --gpu "$GPU" --cuda-reason "$CUDA_REASON" --budget "$BUDGET" --seconds "$SECONDS"; then
    say "error: could not write the results file"
    exit 1
fi
say "results: $OUT_DIR/gpu-check.json, $OUT_DIR/gpu-check.md ($SECONDS s in all)"
exit "$FAILED"
