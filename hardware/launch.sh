#!/usr/bin/env bash
# Start the 1 kHz controller next to a robot driver, as measured best on a small x86 host
# (docs/realtime.md): the controller pinned to the last core and spinning, the driver on
# the others. Usage:
#   hardware/launch.sh ROBOT_HOST:PORT [PARAMS_JSON] [extra `jaxcollab run` flags...]
# e.g. hardware/launch.sh 192.168.1.20:5005 hardware/params.example.json --duration 600
# Read hardware/README.md (the checklist) before running this next to a person.
set -euo pipefail
robot=${1:?usage: launch.sh ROBOT_HOST:PORT [PARAMS_JSON] [jaxcollab run flags...]}
shift
params=()
if [[ $# -gt 0 && $1 == *.json ]]; then
  params=(--params "$1")
  shift
fi
last=$(($(nproc) - 1))
# Memory locking (mlockall) needs CAP_IPC_LOCK or a large enough memlock limit.
ulimit -l unlimited 2>/dev/null || echo "launch.sh: cannot raise the memlock limit; the loop runs unlocked" >&2
# CPU frequency: ask for the performance governor where the kernel exposes it (root).
for g in /sys/devices/system/cpu/cpu*/cpufreq/scaling_governor; do
  [[ -w $g ]] && echo performance >"$g" || true
done
mkdir -p runs
stamp=$(date +%Y%m%d-%H%M%S)
# `jaxcollab run` pins itself to --core (default: the last core) and logs what it applied;
# --fifo stays 0 (spinning measured better than SCHED_FIFO here; try --fifo 50 on an
# isolated core of a PREEMPT_RT kernel). The safety layer is always on; --v-tcp-max
# defaults to 0.25 m/s (ISO 10218-1 reduced speed); pass --safety FILE for your sensor's
# range and your tool (hardware/safety.example.json); --reset stays manual (the hand
# released, then the driver's resume) for hand guiding.
exec jaxcollab run --robot "$robot" --core "$last" "${params[@]}" \
  --json "runs/$stamp.json" --plot "runs/$stamp.png" "$@"
