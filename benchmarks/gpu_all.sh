#!/usr/bin/env bash
# Issue 12's GPU measurements in one call, from the repository root of the GPU machine
# (one H100 or H200, Python 3.12 with JAX for CUDA; the MuJoCo/MJX wheels of
# ../shared/tools/device-wheels.sh in .whl/, carried with the repository):
#
#   1. numerics:   benchmarks/gpu_check.py, the GPU against its own host's CPU, float32
#                  -> benchmarks/results/gpu_check.json (exit 1 if a check fails)
#   2. throughput: benchmarks/rollout_throughput.py at B = 262,144, 500 samples:
#                  mjx_physics, closed-loop MJX and kinematic with singular_values auto
#                  (the default: plain jnp on GPU), and closed-loop MJX with gram
#                  (cuSOLVER calls) for comparison -> rollout_throughput.json
#   3. tuning:     HOOK: benchmarks/gpu_tuning.sh, if present (another part of issue 12)
#
#   bash benchmarks/gpu_all.sh                # everything (< 9 min on one H100)
#   bash benchmarks/gpu_all.sh numerics throughput   # only those parts; a part cut
#   bash benchmarks/gpu_all.sh tuning                # short by the budget: a 2nd call
#   GPU_ALL_SMOKE=1 bash benchmarks/gpu_all.sh       # CPU-sized dry run, CPU vs CPU,
#                                                    # results under /tmp/gpu_all_smoke
# Each part's output is also kept in $RESULTS/gpu_all_<part>.log. The script goes on
# after a failed part and exits non-zero at the end if any failed.
set -uo pipefail
cd "$(dirname "$0")/.."
SMOKE=${GPU_ALL_SMOKE:-0}
PARTS=${*:-numerics throughput tuning}

if [ -d .whl ] && ! python3 -c "import mujoco, mujoco.mjx" 2>/dev/null; then
    python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl/*.whl
    export PYTHONPATH=/tmp/site:$PWD
fi
export PYTHONPATH=${PYTHONPATH:-$PWD}
unset JAX_ENABLE_X64 JAX_DEFAULT_MATMUL_PRECISION  # the library sets its own precision

if [ "$SMOKE" = 1 ]; then
    export JAX_PLATFORMS=cpu
    RESULTS=${RESULTS:-/tmp/gpu_all_smoke}
    CHECK=(--devices cpu,cpu --experiments singularity,operator --duration 0.3 --points 4
           --scenarios 1 --study-duration 0.3)
    THROUGHPUT=(--batches 64 --steps 50)
    LIMIT=900
    GPU_ALL_BUDGET=${GPU_ALL_BUDGET:-3600}
else
    RESULTS=${RESULTS:-benchmarks/results}
    CHECK=(--devices gpu,cpu)
    THROUGHPUT=(--batches 262144 --steps 500)
    LIMIT=300  # seconds per part at most; all parts together stop at BUDGET
    nvidia-smi -L || true
fi
export RESULTS
mkdir -p "$RESULTS"
python3 -c "import jax; print('jax', jax.__version__, jax.devices())"

BUDGET=${GPU_ALL_BUDGET:-530}  # [s] for all parts: one device call of < 9 minutes
failed=()
part() {  # part NAME COMMAND...: run it with a time limit, log it, note a failure
    local name=$1
    shift
    local limit=$((BUDGET - SECONDS < LIMIT ? BUDGET - SECONDS : LIMIT))
    if [ "$limit" -lt 20 ]; then
        echo "== $name: skipped, the budget is spent (run: bash benchmarks/gpu_all.sh $name)"
        failed+=("$name")
        return
    fi
    echo "== $name (at most $limit s): $*"
    local start=$SECONDS
    timeout "$limit" "$@" 2>&1 | tee "$RESULTS/gpu_all_$name.log"
    local rc=${PIPESTATUS[0]}
    echo "== $name: exit $rc after $((SECONDS - start)) s"
    [ "$rc" = 0 ] || failed+=("$name")
}

for p in $PARTS; do
    case $p in
    numerics)
        part numerics python3 benchmarks/gpu_check.py "${CHECK[@]}" --json "$RESULTS/gpu_check.json"
        ;;
    throughput)
        part throughput python3 benchmarks/rollout_throughput.py "${THROUGHPUT[@]}" \
            --plants mjx_physics,mjx,kinematic,mjx:gram --singular-values auto --no-baseline \
            --json "$RESULTS/rollout_throughput.json"
        ;;
    tuning)
        # ---- HOOK: the tuning measurements (issue 12, part 3) -------------------------
        # benchmarks/gpu_tuning.sh writes tuning_step.json, grid_vs_gradient.json, ...
        # into $OUT; it gets the same results folder and, in smoke mode, the CPU.
        if [ -f benchmarks/gpu_tuning.sh ]; then
            part tuning env OUT="$RESULTS" GPU_TUNING_SMOKE="$SMOKE" bash benchmarks/gpu_tuning.sh
        else
            echo "== tuning: benchmarks/gpu_tuning.sh not present, skipped"
        fi
        # -------------------------------------------------------------------------------
        ;;
    *)
        echo "unknown part $p (numerics, throughput, tuning)"
        failed+=("$p")
        ;;
    esac
done
ls -l "$RESULTS"/*.json
if [ ${#failed[@]} -gt 0 ]; then
    echo "FAILED: ${failed[*]}"
    exit 1
fi
echo "all parts ok"
