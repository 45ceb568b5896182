"""Write BENCHMARKS.md from the JSON files the benchmarks wrote (never edit it by hand).

CPU results are in ``benchmarks/results/``, those the GPU machine wrote in
``benchmarks/results/gpu/`` (copied as they came back): each table shows them side by
side, a GPU run never replaces a CPU one. ``tests/test_benchmarks_md.py`` regenerates
the file and fails on any difference.

    python benchmarks/tables.py
"""

import json
from pathlib import Path

from jaxcollab.studies import study_file

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
GPU = RESULTS / "gpu"
OUTPUT = HERE.parent / "BENCHMARKS.md"


def _load(path):
    return json.loads(path.read_text()) if path.exists() else None


def _both(name):
    """``[(where, data)]`` for the CPU's and the GPU's file of that name, where present."""
    return [(w, d) for w, d in (("CPU", _load(RESULTS / name)), ("GPU", _load(GPU / name))) if d]


def _f(x, fmt):
    return "-" if x is None else format(x, fmt)


def _state(d):
    return "" if d.get("complete", True) else " **(incomplete: the run was cut short)**"


def _feasible_points(r):
    """The grid's feasible count, where its script recorded the best among them."""
    n = r.get("grid_feasible_points")
    return "" if n is None else f" (best of {n} feasible)"


def step_timing():
    r = _load(RESULTS / "step_timing.json")
    if r is None:
        return []
    lines = [
        "## One controller step and its kinematics (`benchmarks/step_timing.py`)",
        "",
        f"{r['device']}; {r['machine']}{_state(r)}.",
        "`python benchmarks/step_timing.py --json benchmarks/results/step_timing.json`",
        "",
        "| what | dtype | median from Python [µs] | p99 from Python [µs] | per step inside `lax.scan` [µs] |",
        "|---|---|---|---|---|",
    ]
    lines += [
        f"| {x['what']} | {x['dtype']} | {x['median_us']:.0f} | {x['p99_us']:.0f} | {x['scan_us']:.2f} |"
        for x in r["records"]
    ]
    return lines + [""]


def step_latency():
    r = _load(RESULTS / "step_latency.json")
    if r is None:
        return []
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
        f"| same step, plain NumPy float64 (`jaxcollab.reference`) | {r['numpy_calls']:,} "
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


def gpu_check():
    r = _load(GPU / "gpu_check.json")
    if r is None:
        return []
    lines = [
        "## The GPU against the CPU (`benchmarks/gpu_check.py`)",
        "",
        f"{r['device']} against {r['reference']}, {r['dtype']}, `{r['method']}` on both; "
        f"{r['machine']}{_state(r)}. Floor: CPU float32 against CPU float64; tolerance: "
        f"max({r['floor_factor']} × floor, a minimum). **{'ok' if r['ok'] else 'FAILED'}** "
        f"({r.get('seconds') or 0:.0f} s).",
        "",
        "| check | GPU vs CPU | floor | tolerance | ok |",
        "|---|---|---|---|---|",
    ]
    for c in r["checks"]:
        tol = _f(c["tolerance"], ".3g") if c["checked"] else "not checkable (floor unbounded)"
        lines.append(
            f"| {c['name']} | {_f(c['error'], '.3g')} | {_f(c['floor'], '.3g')} | {tol} | {c['ok']} |"
        )
    return lines + [""]


def rollout_throughput():
    runs = _both("rollout_throughput.json")
    if not runs:
        return []
    lines = [
        "## Closed-loop rollouts (`benchmarks/rollout_throughput.py`)",
        "",
        "Controller (all four constraints, virtual arm) + plant steps per second, float32,",
        "vmapped over parameters and initial states; `mjx_physics` is `mjx.step` alone on the",
        "same model; the ratio is closed-loop MJX over it at the same batch, in the same run.",
        "",
    ]
    for where, r in runs:
        lines += [f"{where}: {r['device']}; {r['machine']}{_state(r)}.", ""]
    lines += [
        "| device | plant | method | batch | steps/s | × physics | compile [s] |",
        "|---|---|---|---|---|---|---|",
    ]
    for _, r in runs:
        for x in r["records"]:
            lines.append(
                f"| {x['device']} | {x['plant']} | {x['method'] or '-'} | {x['batch']:,} | "
                f"{x['steps_per_s']:,.0f} | {_f(x.get('ratio_to_physics'), '.2f')} | "
                f"{_f(x.get('compile_s'), '.0f')} |"
            )
    return lines + [""]


def _earlier_study(scenarios, study="mth_dth.toml"):
    """A note where a result ran on another number of training scenarios than the study
    file holds now (a result of the study as it was then), else ""."""
    now = study_file.load(HERE.parent / "tuning" / study)["problem"]["scenarios"]
    if scenarios == now:
        return ""
    return (
        f" **A result of an earlier study** ({scenarios} scenarios; the study file now "
        f"trains on {now}, its generator changed too: docs/tuning.md, Measurements)."
    )


def tuning_step():
    runs = _both("tuning_step.json")
    if not runs:
        return []
    lines = [
        "## One tuning step (`benchmarks/tuning_step.py`)",
        "",
        "Adam on `m_th`, `d_th` of `tuning/mth_dth.toml`'s loss: value and gradient over",
        "scenarios × starts rollouts; temporaries as XLA accounts them (`memory_analysis`).",
        "",
        "| device | scenarios × starts | horizon [s] | chunk | step [s] | compile [s] | temporaries [MB] | peak [MB] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for _, r in runs:
        for x in r["records"]:
            lines.append(
                f"| {r['device']} | {x['scenarios']:,} × {x['starts']} | {x['horizon_s']:g} | "
                f"{x['chunk']} | {x['step_s']:.3f} | {x['compile_s']:.0f} | {x['temp_mb']:.0f} | "
                f"{_f(x['peak_mb'], '.0f')} |"
            )
    lines.append("")
    for where, r in runs:
        if "ratio" in r:
            lines.append(
                f"{where} ({r['machine']}{_state(r)}): largest / smallest step time "
                f"**{r['ratio']:.2f}x** (target on one GPU: ≤ {r['target_ratio']:g}x)."
            )
    return lines + [""]


def grid_vs_gradient():
    runs = _both("grid_vs_gradient.json")
    if not runs:
        return []
    lines = [
        "## Grid versus gradient (`tuning/grid_vs_gradient.py`)",
        "",
        "`m_th` × `d_th` on the loss of `tuning/mth_dth.toml` (in "
        + ", ".join(sorted({r.get("dtype", "float32") for _, r in runs}))
        + "); seconds include compilation",
        "(the GPU's grid also timed a second time, compiled). Load average: 1 min, before and",
        "after the grid.",
        "",
        "| device | way | best loss | rollouts | seconds | best m_th | best d_th |",
        "|---|---|---|---|---|---|---|",
    ]
    for _, r in runs:
        if "grad_best_loss" not in r:
            continue
        for way, label in (
            ("grid", f"grid {r['grid']}" + _feasible_points(r)),
            ("grad", f"gradient, {r['starts']} starts × {r['steps']} steps"),
        ):
            p = r[f"{way}_best_params"]
            lines.append(
                f"| {r['device']} | {label} | {r[f'{way}_best_loss']:.5f} | {r[f'{way}_rollouts']} | "
                f"{r[f'{way}_seconds']:.1f} | {p['m_th']:.4f} | {p['d_th']:.4f} |"
            )
    lines.append("")
    cpu = dict(runs).get("CPU")
    for where, r in runs:
        if "grad_best_loss" not in r:
            continue
        pr = r["paper_rules"]
        load = "/".join(f"{x:.1f}" for x in r.get("grid_load_average", [])) or "not recorded"
        lines.append(
            f"{where}: {r.get('device', '')}, {r['scenarios']} scenarios of {r['horizon_s']:g} s; {r['machine']}"
            f"{_state(r)}; grid load average {load}. Gradient/grid: loss {r['loss_gap']:+.2%}, "
            f"rollouts {r['rollout_ratio']:.3f} (targets: within {r['targets']['loss_gap']:.0%}, "
            f"≤ {r['targets']['rollout_ratio']:g}). On the paper's Algorithm 1: preset "
            f"{pr['preset']:.4f}, grid best {pr['grid_best']:.4f}, gradient best {pr['grad_best']:.4f}."
            + _earlier_study(r["scenarios"])
        )
        if where == "GPU":
            gpu_s = r.get("grid_seconds_compiled") or r["grid_seconds"]
            own = r.get("cpu_grid", {})
            if "grid_seconds" in own:
                lines.append(
                    f"GPU grid {gpu_s:.1f} s compiled ({r['grid_seconds']:.1f} s with compilation) "
                    f"against the same machine's CPU in the same run ({own['machine']}): "
                    f"{own['grid_seconds']:.1f} s, **{own['grid_seconds'] / gpu_s:.0f}x** "
                    f"({own['grid_seconds'] / r['grid_seconds']:.0f}x with compilation; target "
                    f"≥ {r['targets']['grid_speedup_vs_cpu']}x)."
                )
            if cpu and cpu.get("grid") == r["grid"] and "grid_seconds" in cpu:
                load = "/".join(f"{x:.1f}" for x in cpu.get("grid_load_average", [])) or "?"
                lines.append(
                    f"Against this project's CPU above ({cpu['grid_seconds']:.0f} s at load "
                    f"{load}, contended): {cpu['grid_seconds'] / gpu_s:.0f}x."
                )
        lines.append("")
    return lines


def tuning_generalize():
    g = _load(GPU / "tuning_generalize.json")
    if g is None:
        return []
    lines = [
        "## Tuning at GPU scale (`benchmarks/tune_generalize.py`: `jaxcollab tune tuning/mth_dth.toml`)",
        "",
        f"{g['device']}; {g['machine']}{_state(g)}; settings {', '.join(g['settings'])}.",
        "",
    ]
    r = g.get("summary")
    if r is None:
        return lines + [f"Cut short after {len(g['records'])} optimizer steps.", ""]
    lines += [
        f"{r['scenarios']['training']:,} training scenarios, {r['scenarios'].get('held_out', 0)} "
        f"held-out, Sec. IV-C: {'operator' in r['scenarios']}; {r['rollouts']:,} rollouts, "
        f"{r['seconds']:.0f} s of tuning, {g['seconds']:.0f} s in all.",
        f"Paper parameters {r['paper_params']}, tuned {r['best_params']}.",
        "",
        "| scenarios | rules | paper loss | tuned loss |",
        "|---|---|---|---|",
    ]
    for name, by_rules in r["evaluation"].items():
        for rules, e in by_rules.items():
            lines.append(
                f"| {name} | {rules} | {e['paper']['loss']:.4f} | {e['tuned']['loss']:.4f} |"
            )
    return lines + [""]


def sharded_sweep():
    recs = _load(RESULTS / "sharded_sweep.json") or []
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


def tuner_comparison():
    d = _load(RESULTS / "tuner_comparison.json")
    if not d:
        return []
    fmt = lambda x: "none feasible" if x is None else f"{x:.4f}"
    g, c = d["gradient"], d["cma_es"]
    lines = [
        "## Gradient tuning against CMA-ES (`benchmarks/tuner_comparison.py`)",
        "",
        f"`{d['study']}` ({', '.join(d['params'])}; {d['scenarios']} scenarios of "
        f"{d['horizon_s']:g} s, {d.get('dtype', 'float32')}): the best feasible objective "
        "after the budget, "
        f"{d['budget_rollouts']} rollouts (CMA-ES: the whole generations within it). A "
        "gradient rollout runs forward and backward.",
        f"{d['device']}; {d['machine']}; load {d['load_average_1min_at_end']:.1f} at the end."
        + _earlier_study(d["scenarios"]),
        "",
        "| tuner | best feasible objective | rollouts | wall [s] |",
        "|---|---|---|---|",
        f"| gradient (Adam, augmented Lagrangian; {g['starts']} starts x {g['steps']} steps) "
        f"| {fmt(g['best_loss'])} | {g['rollouts'][-1]} | {g['seconds']:.0f} |",
    ]
    lines += [
        f"| CMA-ES (evosax), seed {r['seed']} ({c['population']} x {c['generations']}) "
        f"| {fmt(r['best_loss'])} | {r['rollouts'][-1]} | {r['seconds']:.0f} |"
        for r in c["runs"]
    ]
    return lines + [
        "",
        "![best feasible objective against rollouts](benchmarks/results/tuner_comparison.png)",
        "",
    ]


def render():
    """BENCHMARKS.md's text, from the results files alone."""
    lines = [
        "# Benchmarks",
        "",
        "Generated by `python benchmarks/tables.py` from `benchmarks/results/` (CPU: this",
        "project's shared 2-core machine, the load average given with each run) and",
        "`benchmarks/results/gpu/` (what the GPU machine wrote, `benchmarks/gpu.sh`). Machines",
        "are shared and noisy: compare figures of one run only.",
        "",
    ]
    for section in (
        gpu_check,
        rollout_throughput,
        tuning_step,
        grid_vs_gradient,
        tuning_generalize,
        tuner_comparison,
        step_timing,
        step_latency,
        sharded_sweep,
    ):
        lines += section()
    return "\n".join(lines)


def main():
    OUTPUT.write_text(render())


if __name__ == "__main__":
    main()
