"""Write BENCHMARKS.md from the JSON files in benchmarks/results/ (run after a benchmark)."""

import json
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def step_timing():
    path = RESULTS / "step_timing.json"
    if not path.exists():
        return []
    r = json.loads(path.read_text())
    lines = [
        "## One controller step and its kinematics (`benchmarks/step_timing.py`)",
        "",
        f"Machine: {r['machine']}, `XLA_FLAGS=--xla_cpu_use_fusion_emitters=false`.",
        "`python benchmarks/step_timing.py --calls 3000 --scan 10000 --json benchmarks/results/step_timing.json`",
        "",
        "| what | dtype | median from Python [µs] | p99 from Python [µs] | per step inside `lax.scan` [µs] |",
        "|---|---|---|---|---|",
    ]
    lines += [
        f"| {x['what']} | {x['dtype']} | {x['median_us']:.0f} | {x['p99_us']:.0f} | {x['scan_us']:.2f} |"
        for x in r["rows"]
    ]
    lines += [
        "",
        "The step's arithmetic (inside `scan`) is about 15 µs, ten times under the paper's",
        "0.15 ms C++ step. A call from Python costs 25-30 times more: calling a jitted function",
        "with about 50 array leaves, under jax 0.10 on this CPU (the real-time path of issue 5",
        "addresses it).",
        "",
    ]
    return lines


def rollout_throughput():
    path = RESULTS / "rollout_throughput.json"
    if not path.exists():
        return []
    recs = json.loads(path.read_text())
    base = [r for r in recs if r["plant"] == "mujoco_c_numpy"]
    lines = [
        "## Closed-loop rollouts (`benchmarks/rollout_throughput.py`)",
        "",
        "Controller (all four constraints, virtual arm) + plant steps per second, float32,",
        "500-sample rollouts vmapped over parameters and initial states. Baseline: a Python",
        "loop of MuJoCo C `mj_step` with the NumPy float64 controller of `tests/reference.py`.",
        "`python benchmarks/rollout_throughput.py --json benchmarks/results/rollout_throughput.json`",
        "",
    ]
    if base:
        lines += [
            f"Baseline on {base[0]['device']}: **{base[0]['steps_per_s']:,.0f} steps/s**.",
            "",
        ]
    lines += [
        "| device | plant | singular values | batch | steps/s | × baseline |",
        "|---|---|---|---|---|---|",
    ]
    b = base[0]["steps_per_s"] if base else None
    for r in recs:
        if r["plant"] == "mujoco_c_numpy":
            continue
        ratio = f"{r['steps_per_s'] / b:,.0f}" if b else "-"
        sv = r.get("singular_values", "svd")
        lines.append(
            f"| {r['device']} | {r['plant']} | {sv} | {r['batch']} | {r['steps_per_s']:,.0f} | {ratio} |"
        )
    return lines + [
        "",
        "GPU rows: one NVIDIA H100 80GB (jax 0.11, CUDA), `--no-baseline`, two calls:",
        "`--batches 1` and `--batches 1024,16384,65536 --singular-values gram,svd` (log in",
        "`results/rollout_throughput_gpu.log`). Larger batches were not tried (device time).",
        "On the GPU, `singular_values=\"gram\"` (eigvalsh of J J^T) is 8-12x faster than",
        "`jnp.linalg.svd`. Batched MJX reaches 13.3M steps/s at batch 65536: 5,400x the",
        "baseline. The kinematic plant is only 1.6x batched MJX there (21.7M): the",
        "controller (two eigendecompositions, real and virtual arm) costs more than an MJX",
        "step of this contact-free, constraint-free model (about 46 ns vs 29 ns per",
        "environment-step), so a 10x ratio would need a controller 14x cheaper.",
        "",
    ]


def main():
    lines = [
        "# Benchmarks",
        "",
        "Machines are shared and noisy: compare figures of one run only.",
        "Regenerate this file with `python benchmarks/tables.py`.",
        "",
    ]
    (Path(__file__).resolve().parent.parent / "BENCHMARKS.md").write_text(
        "\n".join(lines + step_timing() + rollout_throughput())
    )


if __name__ == "__main__":
    main()
