"""m_th and d_th tuned both ways on one loss and one batch of scenarios: a dense grid
sweep and the gradient tuner from several starts (issue 4's study).

    python tuning/grid_vs_gradient.py [--grid 32] [--json benchmarks/results/grid_vs_gradient.json]

Reports the best loss each reaches (among the feasible points, as the tuner picks:
``tuning.best_point``), the rollouts each needed (grid: points x scenarios; gradient:
steps x starts x scenarios, each a forward and a backward pass) and the wall time of
each (compilation included; on a GPU the grid a second time, compiled), then checks both
optima on the paper's Algorithm 1 (``axis_distance="paper"``). On a GPU the same grid is
also timed on the machine's own CPU, in a child process running meanwhile (``cpu_grid``:
the speedup's denominator, measured uncontended in the same run). The JSON is rewritten
after every stage, with the load average around each grid timing.
"""

# isort: off
import jaxcollab  # noqa: F401  (first: it sets the CPU XLA flag before jax is imported)
# isort: on

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np

from jaxcollab.studies import study_file, sweep, tuning

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "benchmarks"))
import _common  # noqa: E402


def timed_grid(prob, points, chunk):
    """The grid's losses, and its wall time with compilation [s], with the load
    average around it (1 min, before and after: shared machines inflate timings)."""
    before = os.getloadavg()[0]
    start = time.perf_counter()
    results = sweep.run(
        study_file.evaluator(prob), points, chunk=chunk, data=prob.data, progress=False
    )
    seconds = time.perf_counter() - start
    return results, seconds, [before, os.getloadavg()[0]]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", type=Path, default=HERE / "mth_dth.toml")
    ap.add_argument("--grid", type=int, default=32, help="points per axis")
    ap.add_argument("--steps", type=int, default=None, help="default: the config's")
    ap.add_argument("--set", action="append", default=[], help="SECTION.KEY=VALUE overrides")
    ap.add_argument("--json", type=Path, default=Path("benchmarks/results/grid_vs_gradient.json"))
    ap.add_argument(
        "--grid-out", type=Path, help="the grid's losses (.npz, .json); default: beside --json"
    )
    ap.add_argument(
        "--cpu-grid",
        choices=["auto", "yes", "no"],
        default="auto",
        help="also time the grid on this machine's CPU, in a child process running "
        "meanwhile (auto: on a GPU; yes: also on the CPU, as the smoke does)",
    )
    ap.add_argument("--grid-only", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    cfg = study_file.override(study_file.load(args.config), args.set)
    study_file.use_dtype(cfg)
    prob = study_file.problem(cfg)
    t_cfg, g_cfg = cfg["tune"], cfg["sweep"]["grid"]
    axes = {k: np.linspace(v["start"], v["stop"], args.grid) for k, v in g_cfg.items()}  # denser
    points = sweep.grid(**axes)
    study_file.check_points(prob, points)
    chunk = study_file._chunk(cfg["sweep"].get("chunk", "auto"))
    steps = args.steps or int(t_cfg["steps"])
    out = _common.Results(
        args.json,
        grid=f"{args.grid}x{args.grid}",
        scenarios=prob.n_scenarios,
        horizon_s=float(cfg["problem"]["duration"]),
        dtype=str(prob.local.dtype),
        starts=len(next(iter(t_cfg["starts"].values()))),
        steps=steps,
        targets={"loss_gap": 0.01, "rollout_ratio": 0.1, "grid_speedup_vs_cpu": 50},
    )
    child = None
    on_gpu = jax.default_backend() != "cpu"
    if not args.grid_only and (args.cpu_grid == "yes" or (on_gpu and args.cpu_grid == "auto")):
        cpu_json = args.json.with_name(args.json.stem + "_cpu_grid.json")
        command = [sys.executable, __file__, "--grid-only", "--json", str(cpu_json)]
        command += [f"--config={args.config}", f"--grid={args.grid}"]
        command += [f"--set={x}" for x in args.set]
        child = subprocess.Popen(command, env=dict(os.environ, JAX_PLATFORMS="cpu"))

    results, seconds, load = timed_grid(prob, points, chunk)
    best = tuning.best_point(results["loss"], results["violation"], points)  # as the tuner's
    grid_best = best["best_params"]
    out.set(
        grid_best_loss=best["best_loss"],
        grid_best_params=grid_best,
        grid_best_violation=best["best_violation"],
        grid_feasible_points=int((results["violation"] <= 0).sum()),
        grid_rollouts=int(len(results["loss"]) * prob.n_scenarios),
        grid_seconds=seconds,
        grid_load_average=load,
    )
    if args.grid_only:
        out.done()
        return
    if on_gpu:  # a second time, compiled (on the CPU compiling is a small part)
        out.set(grid_seconds_compiled=timed_grid(prob, points, chunk)[1])
    meta = {"config": cfg, "device": _common.device_name()}
    sweep.save(args.grid_out or args.json.with_name("grid_vs_gradient_grid"), points, results, meta)

    res = tuning.tune(
        prob,
        tuple(t_cfg["params"]),
        t_cfg["starts"],
        steps=steps,
        learning_rate=float(t_cfg["learning_rate"]),
    )
    grid_rollouts = out.data["grid_rollouts"]
    out.set(
        grad_best_loss=res["best_loss"],
        grad_best_params=res["best_params"],
        grad_best_violation=res["best_violation"],
        grad_rollouts=int(res["rollouts"]),
        grad_seconds=res["seconds"],
        grad_loss_per_step=res["loss"].min(axis=1).tolist(),
        rollout_ratio=res["rollouts"] / grid_rollouts,
        loss_gap=res["best_loss"] / out.data["grid_best_loss"] - 1,
    )
    paper = prob.replace(config=dict(axis_distance="paper"))
    on_paper = lambda values: float(paper.loss(prob.params.replace(**values))[0])
    out.set(
        preset_loss=float(prob.loss(prob.params)[0]),
        paper_rules={
            "preset": on_paper({}),
            "grid_best": on_paper(grid_best),
            "grad_best": on_paper(res["best_params"]),
        },
    )
    if child is not None:  # the CPU's grid, same machine, same run
        try:
            child.wait(timeout=max(1.0, float(os.environ.get("CPU_GRID_WAIT", 60))))
            cpu = json.loads(cpu_json.read_text())
            out.set(cpu_grid={k: cpu[k] for k in ("device", "machine", "grid_seconds")})
        except (subprocess.TimeoutExpired, FileNotFoundError, KeyError) as e:
            child.kill()
            out.set(cpu_grid={"unfinished": f"{type(e).__name__}: the CPU grid was cut short"})
    out.done()
    d = out.data
    print(f"{'':>10} {'best loss':>10} {'rollouts':>9} {'seconds':>8}  best (m_th, d_th)")
    for way in ("grid", "grad"):
        p = d[f"{way}_best_params"]
        print(f"{way:>10} {d[f'{way}_best_loss']:10.5f} {d[f'{way}_rollouts']:9d} "
              f"{d[f'{way}_seconds']:8.1f}  ({p['m_th']:.4f}, {p['d_th']:.4f})")  # fmt: skip
    pr = d["paper_rules"]
    print(
        f"gradient/grid: loss {d['loss_gap']:+.2%}, rollouts {d['rollout_ratio']:.3f}; "
        f"paper's Algorithm 1: preset {pr['preset']:.5f}, grid best {pr['grid_best']:.5f}, "
        f"gradient best {pr['grad_best']:.5f}"
    )
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
