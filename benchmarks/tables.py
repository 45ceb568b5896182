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
        'On the GPU, `singular_values="gram"` (eigvalsh of J J^T) is 8-12x faster than',
        "`jnp.linalg.svd`. Batched MJX reaches 13.3M steps/s at batch 65536: 5,400x the",
        "baseline. The kinematic plant is only 1.6x batched MJX there (21.7M): the",
        "controller (two eigendecompositions, real and virtual arm) costs more than an MJX",
        "step of this contact-free, constraint-free model (about 46 ns vs 29 ns per",
        "environment-step), so a 10x ratio would need a controller 14x cheaper.",
        "",
    ]


def step_latency():
    path = RESULTS / "step_latency.json"
    if not path.exists():
        return []
    r = json.loads(path.read_text())
    d = r["jax_defaults"]
    load = lambda x: "/".join(f"{v:.1f}" for v in x)
    us = lambda x: "-" if x is None else f"{x:.0f}"
    lines = [
        "## The real-time step and the 1 kHz loop (`benchmarks/step_latency.py`)",
        "",
        f"Machine: {r['machine']}; pinned to core {r['pinned_core']}, inline dispatch,",
        f"`XLA_FLAGS={r['xla_flags']}`; load average {load(r['loadavg_before'])} before,",
        f"{load(r['loadavg_after'])} after (1/5/15 min); {r['runtime_s']:.0f} s.",
        "`python benchmarks/step_latency.py --json benchmarks/results/step_latency.json`",
        "(design and breakdown: `hardware/DESIGN.md`).",
        "",
        "| per call from Python, float64 | calls | median [µs] | p99 [µs] | p99.9 [µs] | max [µs] |",
        "|---|---|---|---|---|---|",
        f"| `realtime.CompiledStep` | {r['calls']:,} | {r['median_us']:.1f} | {r['p99_us']:.0f} "
        f"| {r['p999_us']:.0f} | {r['max_us']:.0f} |",
        f"| same, JAX defaults (child process) | {d['calls']:,} | {d['median_us']:.1f} "
        f"| {d['p99_us']:.0f} | {d['p999_us']:.0f} | {d['max_us']:.0f} |",
        f"| same step, plain NumPy float64 (`tests/reference.py`) | {r['numpy_calls']:,} "
        f"| {r['numpy_median_us']:.0f} | | | |",
        "",
        f"NumPy / compiled: **{r['numpy_over_compiled']:.1f}x**. Breakdown of the median: an empty",
        f"AOT call {r['empty_call_median_us']:.1f} µs, the same buffers through an identity",
        f"{r['same_arguments_median_us']:.1f} µs, the tick inside `lax.scan` {r['in_scan_per_step_us']:.1f} µs.",
        "Targets: median ≤ 50 µs, p99.9 ≤ 150 µs (the paper's C++ step: 0.15 ms on average).",
        "",
    ]
    if "loop_ticks" in r:
        fifo = r["loop_fifo_priority"]
        lines += [
            f"Loop: {r['loop_duration_s']:.0f} s at 1 kHz against `jaxcollab robot-sim` (other core), "
            + (f"SCHED_FIFO {fifo}." if fifo else "default scheduling, busy-waiting."),
            "",
            "| ticks | missed deadlines | period mean / std [µs] | jitter p99 / p99.9 / max [µs] "
            "| step in loop median / p99.9 [µs] | watchdog | packets lost or dropped |",
            "|---|---|---|---|---|---|---|",
            f"| {r['loop_ticks']:,} | {r['loop_missed_deadlines']:,} "
            f"| {r['loop_period_mean_us']:.0f} / {r['loop_period_std_us']:.0f} "
            f"| {us(r['loop_jitter_p99_us'])} / {us(r['loop_jitter_p999_us'])} / {us(r['loop_jitter_max_us'])} "
            f"| {us(r['loop_compute_median_us'])} / {us(r['loop_compute_p999_us'])} "
            f"| {', '.join(f'{k} {v}' for k, v in r['loop_faults'].items() if v) or 'none'} "
            f"| {r['loop_robot']['commands_lost'] + sum(r['loop_robot']['commands_dropped'].values()) + sum(r['loop_measurements_dropped'].values())} |",
            "",
        ]
    return lines


def _load(name):
    path = RESULTS / name
    return json.loads(path.read_text()) if path.exists() else None


def grid_vs_gradient():
    lines = []
    for name, where in (
        ("grid_vs_gradient.json", "this CPU"),
        ("gpu/grid_vs_gradient.json", "GPU"),
    ):
        r = _load(name)
        if r is None:
            continue
        lines += [
            f"## Grid versus gradient on {where} (`tuning/grid_vs_gradient.py`)",
            "",
            f"`m_th` × `d_th` on the loss of `tuning/mth_dth.toml`: {r['scenarios']} scenarios of "
            f"{r['horizon_s']:g} s; {r['machine']}.",
            "",
            "| way | best loss | rollouts | seconds (compilation included) | best m_th | best d_th |",
            "|---|---|---|---|---|---|",
        ]
        for way, label in (
            ("grid", f"grid {r['grid']}"),
            ("grad", f"gradient, {r['starts']} starts × {r['steps']} steps"),
        ):
            p = r[f"{way}_best_params"]
            lines.append(
                f"| {label} | {r[f'{way}_best_loss']:.5f} | {r[f'{way}_rollouts']} | "
                f"{r[f'{way}_seconds']:.1f} | {p['m_th']:.4f} | {p['d_th']:.4f} |"
            )
        pr = r["paper_rules"]
        lines += [
            "",
            f"Gradient/grid: loss {r['loss_gap']:+.2%}, rollouts {r['rollout_ratio']:.3f}. On the "
            f"paper's Algorithm 1: the paper's values {pr['preset']:.4f}, grid best "
            f"{pr['grid_best']:.4f}, gradient best {pr['grad_best']:.4f}.",
            "",
        ]
    return lines


def tuning_step():
    recs = (_load("tuning_step.json") or []) + (_load("gpu/tuning_step.json") or [])
    if not recs:
        return []
    lines = [
        "## One tuning step (`benchmarks/tuning_step.py`)",
        "",
        "`value_and_grad` of the loss of `tuning/mth_dth.toml` in `m_th`, `d_th` over one scenario at",
        "Ts = 1 ms. Temporaries as XLA accounts them (`memory_analysis`); the rollout column is the",
        "gradient of the rollout alone, without the per-sample trajectory the metrics read.",
        "",
        "| device | horizon [s] | checkpoint segment | temporaries [MB] | rollout only [MB] | step [s] |",
        "|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['device']} | {r['horizon_s']:g} | {r['checkpoint'] or '-'} | {r['temp_mb']:.1f} | "
        f"{r.get('rollout_only_temp_mb', float('nan')):.2f} | {r['step_s']:.2f} |"
        for r in recs
    ]
    return lines + [""]


def sharded_sweep():
    recs = (_load("sharded_sweep.json") or []) + (_load("gpu/sharded_sweep.json") or [])
    if not recs:
        return []
    lines = [
        "## Sharded sweep (`benchmarks/sharded_sweep.py`)",
        "",
        "Rollouts per second of the `tuning/mth_dth.toml` sweep against the number of devices, the",
        "same points per device in every run; efficiency = throughput / (N × one device's).",
        "",
        "| device | devices | horizon [s] | rollouts/s | efficiency |",
        "|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['device']} | {r['devices']} | {r['horizon_s']:g} | {r['rollouts_per_s']:.1f} | "
        f"{r['efficiency']:.0%} |"
        for r in recs
    ]
    return lines + [""]


def main():
    lines = [
        "# Benchmarks",
        "",
        "Machines are shared and noisy: compare figures of one run only.",
        "Regenerate this file with `python benchmarks/tables.py`.",
        "",
        "**GPU figures below predate the full-precision fix (docs/gpu.md):** they were",
        "measured at JAX's default float32 matmul precision (TF32), where the controller",
        "chatters; `benchmarks/gpu_all.sh` remeasures them (not yet run: no GPU machine",
        "could be started in this session). The CPU figures stand.",
        "",
    ]
    (Path(__file__).resolve().parent.parent / "BENCHMARKS.md").write_text(
        "\n".join(
            lines
            + step_timing()
            + step_latency()
            + rollout_throughput()
            + grid_vs_gradient()
            + tuning_step()
            + sharded_sweep()
        )
    )


if __name__ == "__main__":
    main()
