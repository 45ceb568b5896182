#!/usr/bin/env bash
# Issue 12 part 3 and 5 on the GPU (run from the repository root; benchmarks/gpu_all.sh
# calls it with OUT and GPU_TUNING_SMOKE set and the MJX wheels already installed):
#
#   step:       benchmarks/tuning_step.py: one gradient step, 4 scenarios x 4 starts and
#               1,024 x 8 (6 s), time and peak memory, their ratio -> $OUT/tuning_step.json
#   grid:       tuning/grid_vs_gradient.py: the 32x32 grid (its time against the CPU
#               figure already in the file) and the gradient tuner from 4 starts
#               -> $OUT/grid_vs_gradient.json, $OUT/grid_vs_gradient_grid.{npz,json}
#   generalize: jaxcollab tune tuning/mth_dth.toml on 1,024 training scenarios, 256
#               held-out ones and the Sec. IV-C experiment -> $OUT/tuning_generalize.json
#
#   bash benchmarks/gpu_tuning.sh                    # all three (OUT=benchmarks/results)
#   GPU_TUNING_PARTS="step grid" bash benchmarks/gpu_tuning.sh
#   GPU_TUNING_SMOKE=1 bash benchmarks/gpu_tuning.sh # tiny sizes on the CPU, to /tmp
#
# Every JSON written has a "device" field. A part that fails or runs past its time
# limit is reported and the others still run; the exit status is non-zero then.
set -uo pipefail
cd "$(dirname "$0")/.."
SMOKE=${GPU_TUNING_SMOKE:-0}
PARTS=${GPU_TUNING_PARTS:-step grid generalize}
export PYTHONPATH=${PYTHONPATH:-$PWD}
unset JAX_ENABLE_X64 JAX_DEFAULT_MATMUL_PRECISION  # the library sets its own precision
if [ "$SMOKE" = 1 ]; then
    export JAX_PLATFORMS=cpu
    OUT=${OUT:-/tmp/gpu_tuning_smoke}
    STEP=(--small --calls 1)
    GRID=(--grid 3 --steps 2 --set problem.duration=0.2 --set problem.scenarios=2)
    GEN=(--set problem.scenarios=4 --set problem.duration=0.3 --set tune.steps=2
         --set tune.held_out=4 --set tune.operator=false)
    LIMIT=900
else
    OUT=${OUT:-benchmarks/results}
    STEP=(--calls 2)
    GRID=(--steps 12)  # 12 of the config's 20 Adam steps: each is ~6,000 serial samples
    GEN=(--set problem.scenarios=1024 --set tune.steps=8 --set tune.held_out=256)
    LIMIT=${GPU_TUNING_LIMIT:-200}  # [s] per part
fi
mkdir -p "$OUT"
failed=()
part() {  # part NAME COMMAND...
    local name=$1
    shift
    echo "== gpu_tuning $name: $*"
    local start=$SECONDS
    timeout "$LIMIT" "$@"
    local rc=$?
    echo "== gpu_tuning $name: exit $rc after $((SECONDS - start)) s"
    [ "$rc" = 0 ] || failed+=("$name")
}
for p in $PARTS; do
    case $p in
    step) part step python3 benchmarks/tuning_step.py "${STEP[@]}" --json "$OUT/tuning_step.json" ;;
    grid) part grid python3 tuning/grid_vs_gradient.py "${GRID[@]}" --json "$OUT/grid_vs_gradient.json" ;;
    generalize)
        part generalize python3 -m jaxcollab.cli tune tuning/mth_dth.toml "${GEN[@]}" \
            --out "$OUT/tuning_generalize"
        [ -f "$OUT/tuning_generalize/summary.json" ] &&
            cp "$OUT/tuning_generalize/summary.json" "$OUT/tuning_generalize.json"
        ;;
    *) echo "unknown part $p (step, grid, generalize)"; failed+=("$p") ;;
    esac
done
if [ ${#failed[@]} -gt 0 ]; then
    echo "gpu_tuning FAILED: ${failed[*]}"
    exit 1
fi
echo "gpu_tuning: all parts ok"
