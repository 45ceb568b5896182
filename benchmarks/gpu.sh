#!/usr/bin/env bash
# The GPU measurements, one part per device call, from the repository root of the GPU
# machine (one H100 or H200; the project not installed: PYTHONPATH holds the checkout
# and the MuJoCo/MJX wheels, see docs/gpu.md):
#
#   OUT=DIR bash benchmarks/gpu.sh PART      PART: numerics, throughput, step, grid, generalize
#
#   numerics    benchmarks/gpu_check.py: GPU vs CPU float32, floors from CPU float64
#   throughput  benchmarks/rollout_throughput.py at B = 262,144, 500 samples
#   step        benchmarks/tuning_step.py: one tuning step, 4 x 4 and 1,024 x 8 (6 s)
#   grid        tuning/grid_vs_gradient.py: the 32 x 32 grid and the gradient tuner
#   generalize  benchmarks/tune_generalize.py: jaxcollab tune's study, 1,024 training scenarios
#
# First a preflight of a few seconds (imports, versions, JAX's first device a GPU:
# a CPU fallback stops here instead of passing for a GPU result). The part's JSON files
# go to $OUT as they are, rewritten after every record; its log ($OUT/PART.log) and
# everything else (HLO, arrays, figures) go into one archive, $OUT/PART-extra.tar.gz.
# Each part runs under `timeout` (GPU_PART_LIMIT, default 470 s: the device call's
# 10 minutes less the start, the wheels and the transfers; 1800 s in smoke mode).
#
#   GPU_SMOKE=1 OUT=/tmp/gpu_smoke bash benchmarks/gpu.sh PART   # the same commands,
#       tiny sizes, on the CPU: run it in a venv without the project, PYTHONPATH=.
set -uo pipefail
cd "$(dirname "$0")/.."
PART=${1:?usage: OUT=DIR bash benchmarks/gpu.sh numerics|throughput|step|grid|generalize}
OUT=${OUT:?set OUT to the folder the results go to}
SMOKE=${GPU_SMOKE:-0}
LIMIT=${GPU_PART_LIMIT:-$([ "$SMOKE" = 1 ] && echo 1800 || echo 470)}
export GPU_SMOKE=$SMOKE PYTHONPATH=${PYTHONPATH:-$PWD}
unset JAX_ENABLE_X64 JAX_DEFAULT_MATMUL_PRECISION  # the library sets its own precision
if [ "$SMOKE" = 1 ]; then export JAX_PLATFORMS=cpu; else export JAX_PLATFORMS=cuda,cpu; fi
EXTRA="$OUT/$PART-extra"
mkdir -p "$OUT" "$EXTRA"
LOG="$OUT/$PART.log"

python3 - <<'EOF' 2>&1 | tee "$LOG" || exit 1
import importlib.metadata as md, os, sys, time
t0 = time.perf_counter()
import jaxcollab  # first: it sets the CPU XLA flag (jaxlib < 0.11) before jax is imported
import jax, mujoco, optax  # noqa: F401
from jaxcollab import models
from jaxcollab.sim._mjx import mjx  # noqa: F401
sys.path.insert(0, "benchmarks")
import _common
versions = {p: md.version(p) for p in ("jax", "jaxlib", "mujoco", "mujoco-mjx", "optax")}
print("preflight:", versions, "XLA_FLAGS=%r" % os.environ.get("XLA_FLAGS", ""))
print("preflight: jaxcollab", jaxcollab.__file__, "models", models.root())
print("preflight: devices", jax.devices(), "|", _common.machine())
_common.require_gpu()
print(f"preflight: ok ({time.perf_counter() - t0:.1f} s)")
EOF
[ "$SMOKE" = 1 ] || nvidia-smi -L 2>&1 | tee -a "$LOG"

if [ "$SMOKE" = 1 ]; then
    CHECK=(--smoke)
    THROUGHPUT=(--batches 8,32 --steps 20)
    STEP=(--small --calls 1)
    GRID=(--grid 3 --steps 2 --set problem.duration=0.2 --set problem.scenarios=2 --cpu-grid yes)
    export CPU_GRID_WAIT=600
    GEN=(--set problem.scenarios=4 --set problem.duration=0.3 --set tune.steps=2
         --set tune.held_out=4 --set tune.operator=false)
else
    CHECK=()
    THROUGHPUT=(--batches 262144 --steps 500)
    STEP=(--calls 2)
    GRID=()
    GEN=(--set problem.scenarios=1024 --set tune.held_out=256)
fi
# The tuning study runs in float32 on the GPU, for throughput (the study's float64 is
# the CPU's reference); the grid against the gradient runs in the study's own dtype, so
# that it answers for the committed tune (tuning/mth_dth.summary.json).
F32=(--set problem.dtype=float32)

run() {  # the part's command under its time limit, logged
    echo "== $PART (at most $LIMIT s): $*" | tee -a "$LOG"
    local start=$SECONDS
    timeout "$LIMIT" "$@" 2>&1 | tee -a "$LOG"
    local rc=${PIPESTATUS[0]}
    echo "== $PART: exit $rc after $((SECONDS - start)) s" | tee -a "$LOG"
    return "$rc"
}

case $PART in
numerics)
    run python3 benchmarks/gpu_check.py "${CHECK[@]}" --work "$EXTRA/work" --json "$OUT/gpu_check.json" ;;
throughput)
    run python3 benchmarks/rollout_throughput.py "${THROUGHPUT[@]}" \
        --runs mjx_physics,mjx,kinematic,mjx:gram,mjx:svd \
        --budget-s "${GPU_THROUGHPUT_BUDGET:-$((LIMIT / 2))}" \
        --hlo "$EXTRA/hlo" \
        --json "$OUT/rollout_throughput.json" ;;
step)
    run python3 benchmarks/tuning_step.py "${STEP[@]}" --json "$OUT/tuning_step.json" ;;
grid)
    run python3 tuning/grid_vs_gradient.py "${GRID[@]}" --json "$OUT/grid_vs_gradient.json" \
        --grid-out "$EXTRA/grid_vs_gradient_grid" ;;
generalize)
    run python3 benchmarks/tune_generalize.py "${GEN[@]}" "${F32[@]}" --out "$EXTRA/tuning_generalize" \
        --json "$OUT/tuning_generalize.json" ;;
*)
    echo "unknown part $PART" | tee -a "$LOG"
    false ;;
esac
rc=$?
tar -czf "$OUT/$PART-extra.tar.gz" -C "$OUT" "$PART-extra" && rm -rf "$EXTRA"
ls -l "$OUT"
exit $rc
