"""One gradient-tuning step: memory and time against the rollout horizon, with and
without ``jax.checkpoint`` (issue 4).

The step is ``jax.value_and_grad`` of the loss of ``tuning/mth_dth.toml`` with respect to
``m_th`` and ``d_th`` over its scenarios, at Ts = 1 ms. Memory is XLA's own account of
the compiled program (``memory_analysis``: temporaries + arguments + outputs), also for
the rollout's gradient alone (without the trajectory the metrics read, which is stored
whole: about 300 bytes per sample); time is the median of a few warm calls. Prints a
table and writes a JSON list of records.

    python benchmarks/tuning_step.py --json benchmarks/results/tuning_step.json
"""

# isort: off
import jaxcollab  # noqa: F401  (first: it sets the CPU XLA flag before jax is imported)
# isort: on

import argparse
import json
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollab import sim
from jaxcollab.studies import study_file

ROOT = Path(__file__).resolve().parent.parent


def rollout_memory(prob):
    """Temporaries of the gradient of the rollout alone (one float kept per sample):
    what checkpointing bounds, without the trajectory the metrics read."""
    rollout = sim.make_rollout(
        prob.robot,
        prob.config,
        base_period=prob.base_period,
        record=lambda s: s.q[0],
        checkpoint=prob.checkpoint,
        jit=False,
    )
    scenario = jax.tree.map(lambda x: x[0], prob.scenarios)
    dtype = prob.local.dtype
    q0, qb0 = jnp.asarray(prob.robot.q_home, dtype), jnp.zeros(3, dtype)
    f = lambda x: rollout(prob.params.replace(m_th=x), scenario, q0, qb0)[-1]
    compiled = jax.jit(jax.grad(f)).lower(jnp.asarray(0.06, dtype)).compile()
    return compiled.memory_analysis().temp_size_in_bytes / 1e6


def measure(prob, calls):
    def loss(x):
        return prob.loss(prob.params.replace(m_th=x[0], d_th=x[1]))[0]

    x = jnp.asarray([0.06, 0.12], prob.local.dtype)
    t0 = time.perf_counter()
    compiled = jax.jit(jax.value_and_grad(loss)).lower(x).compile()
    compile_s = time.perf_counter() - t0
    mem = compiled.memory_analysis()
    jax.block_until_ready(compiled(x))
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(x))
        times.append(time.perf_counter() - t0)
    stats = jax.devices()[0].memory_stats() or {}
    return {
        "temp_mb": mem.temp_size_in_bytes / 1e6,
        "total_mb": (mem.temp_size_in_bytes + mem.argument_size_in_bytes + mem.output_size_in_bytes)
        / 1e6,
        "peak_mb": stats.get("peak_bytes_in_use", float("nan")) / 1e6,
        "step_s": float(np.median(times)),
        "compile_s": compile_s,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", type=Path, default=ROOT / "tuning" / "mth_dth.toml")
    ap.add_argument("--horizons", type=float, nargs="+", default=[2.5, 5.0, 10.0, 20.0])
    ap.add_argument("--scenarios", type=int, default=1)
    ap.add_argument("--calls", type=int, default=3)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    cfg = study_file.load(args.config)
    device = f"{jax.devices()[0].platform}:{jax.devices()[0].device_kind}"
    rows = []
    print(
        f"{'horizon [s]':>11} {'checkpoint':>10} {'temp MB':>9} {'total MB':>9} "
        f"{'rollout MB':>10} {'step s':>8} {'compile s':>9}"
    )
    for horizon in args.horizons:
        n = int(round(horizon / 1e-3))
        for segment in (None, int(math.sqrt(n))):
            problem = dict(cfg["problem"], duration=horizon, scenarios=args.scenarios)
            problem["checkpoint"] = segment
            prob = study_file.problem(dict(cfg, problem=problem))
            r = measure(prob, args.calls)
            r["rollout_only_temp_mb"] = rollout_memory(prob)
            r |= {"device": device, "horizon_s": horizon, "samples": n, "checkpoint": segment}
            r |= {"scenarios": args.scenarios, "dtype": str(prob.local.dtype)}
            rows.append(r)
            print(
                f"{horizon:11.1f} {segment or '-':>10} {r['temp_mb']:9.1f} {r['total_mb']:9.1f} "
                f"{r['rollout_only_temp_mb']:10.2f} "
                f"{r['step_s']:8.3f} {r['compile_s']:9.1f}",
                flush=True,
            )
    if args.json:
        old = json.loads(args.json.read_text()) if args.json.exists() else []
        old = [o for o in old if o.get("device") != device]
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(old + rows, indent=2) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
