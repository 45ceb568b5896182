"""m_th and d_th tuned both ways on one loss and one batch of scenarios: a dense grid
sweep and the gradient tuner from several starts (issue 4's study).

    python tuning/grid_vs_gradient.py [--grid 32] [--json benchmarks/results/grid_vs_gradient.json]

Reports the best loss each reaches, the rollouts each needed (grid: points x
scenarios; gradient: steps x starts x scenarios, each a forward and a backward pass)
and the wall time of each (compilation included, measured separately too), then checks
both optima on the paper's Algorithm 1 (``axis_distance="paper"``).
"""

# isort: off
import jaxcollab  # noqa: F401  (first: it sets the CPU XLA flag before jax is imported)
# isort: on

import argparse
import json
import os
import platform
import time
from pathlib import Path

import jax
import numpy as np

from jaxcollab.studies import study_file, sweep, tuning

HERE = Path(__file__).resolve().parent


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", type=Path, default=HERE / "mth_dth.toml")
    ap.add_argument("--grid", type=int, default=32, help="points per axis")
    ap.add_argument("--steps", type=int, default=None, help="default: the config's")
    ap.add_argument("--set", action="append", default=[], help="SECTION.KEY=VALUE overrides")
    ap.add_argument("--json", type=Path, default=Path("benchmarks/results/grid_vs_gradient.json"))
    args = ap.parse_args()
    cfg = study_file.override(study_file.load(args.config), args.set)
    prob = study_file.problem(cfg)
    t_cfg, g_cfg = cfg["tune"], cfg["sweep"]["grid"]
    axes = {
        k: np.linspace(v["start"], v["stop"], args.grid) for k, v in g_cfg.items()
    }  # the example's box, denser
    points = sweep.grid(**axes)
    study_file.check_points(prob, points)

    chunk = study_file._chunk(cfg["sweep"].get("chunk", "auto"))
    run_grid = lambda: sweep.run(study_file.evaluator(prob), points, chunk=chunk, data=prob.data)
    start = time.perf_counter()
    results = run_grid()
    grid_seconds = time.perf_counter() - start  # compilation included
    warm_seconds = None
    if jax.default_backend() != "cpu":  # cheap there: time it again, compiled
        start = time.perf_counter()
        run_grid()
        warm_seconds = time.perf_counter() - start
    i = int(np.nanargmin(results["loss"]))
    grid_best = {k: float(v[i]) for k, v in points.items()}
    meta = {"config": cfg, "device": str(jax.devices()[0].device_kind)}
    sweep.save(Path(args.json).with_name("grid_vs_gradient_grid"), points, results, meta)

    steps = args.steps or int(t_cfg["steps"])
    res = tuning.tune(
        prob,
        tuple(t_cfg["params"]),
        t_cfg["starts"],
        steps=steps,
        learning_rate=float(t_cfg["learning_rate"]),
    )
    grad_best = res["best_params"]

    paper = prob.replace(config=dict(axis_distance="paper"))
    on_paper = lambda values: float(paper.loss(prob.params.replace(**values))[0])
    out = {
        "grid_best_loss": float(results["loss"][i]),
        "grid_rollouts": int(len(results["loss"]) * prob.n_scenarios),
        "grad_best_loss": res["best_loss"],
        "grad_rollouts": int(res["rollouts"]),
        "grid_seconds": grid_seconds,
        "grid_seconds_compiled": warm_seconds,
        "grad_seconds": res["seconds"],
        "grid_best_params": grid_best,
        "grad_best_params": grad_best,
        "grad_loss_per_step": res["loss"].min(axis=1).tolist(),
        "rollout_ratio": res["rollouts"] / (len(results["loss"]) * prob.n_scenarios),
        "loss_gap": res["best_loss"] / float(results["loss"][i]) - 1,
        "preset_loss": float(prob.loss(prob.params)[0]),
        "paper_rules": {
            "preset": on_paper({}),
            "grid_best": on_paper(grid_best),
            "grad_best": on_paper(grad_best),
        },
        "grid": f"{args.grid}x{args.grid}",
        "scenarios": prob.n_scenarios,
        "horizon_s": float(cfg["problem"]["duration"]),
        "starts": len(next(iter(t_cfg["starts"].values()))),
        "steps": steps,
        "device": str(jax.devices()[0].device_kind),
        "load_average_1min_at_end": os.getloadavg()[0],  # shared machines: timings inflate
        "machine": f"{platform.machine()}, {jax.device_count()} {jax.default_backend()} device(s), jax {jax.__version__}",
    }
    old = json.loads(args.json.read_text()) if args.json.exists() else {}
    cpu = old if str(old.get("device", "")).lower() == "cpu" else old.get("cpu_reference")
    if cpu and jax.default_backend() != "cpu":
        out["cpu_reference"] = {k: cpu[k] for k in ("grid_seconds", "grid", "machine") if k in cpu}
        out["grid_speedup_vs_cpu"] = cpu["grid_seconds"] / (warm_seconds or grid_seconds)
    out["targets"] = {"loss_gap": 0.01, "rollout_ratio": 0.1, "grid_speedup_vs_cpu": 50}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2) + "\n")
    print(f"{'':>10} {'best loss':>10} {'rollouts':>9} {'seconds':>8}  best (m_th, d_th)")
    for way, loss, n, s, p in (
        ("grid", out["grid_best_loss"], out["grid_rollouts"], grid_seconds, grid_best),
        ("gradient", out["grad_best_loss"], out["grad_rollouts"], res["seconds"], grad_best),
    ):
        print(f"{way:>10} {loss:10.5f} {n:9d} {s:8.1f}  ({p['m_th']:.4f}, {p['d_th']:.4f})")
    print(
        f"gradient/grid: loss {out['loss_gap']:+.2%}, rollouts {out['rollout_ratio']:.3f}; "
        f"paper's Algorithm 1: preset {out['paper_rules']['preset']:.5f}, grid best "
        f"{out['paper_rules']['grid_best']:.5f}, gradient best {out['paper_rules']['grad_best']:.5f}"
    )
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
