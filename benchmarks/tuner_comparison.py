"""Gradient tuning against CMA-ES at the same rollout budget (issue 17, item 8).

DiffTune (Cheng et al., arXiv 2209.10021) reports that gradient tuning through the
unrolled loop beats gradient-free auto-tuners with far fewer trials. Measured here on
one study (default ``tuning/mth_dth.toml``): the gradient tuner (Adam on the augmented
Lagrangian, K starts x N steps) and CMA-ES (``evosax``, same objective, constraints,
coordinates and ``vmap``; population P x G generations, the most with P G <= K N, from
the first start, several seeds) get the same rollout budget; the best feasible objective
against rollouts for both goes to the JSON and a plot.

    PYTHONPATH=. python benchmarks/tuner_comparison.py [--config tuning/mth_dth.toml]
        [--seeds 3] [--population 8] [--set SECTION.KEY=VALUE ...]

A gradient rollout runs forward and backward (about 3x a forward one): the JSON gives
the wall time of each too, with the machine's load.
"""

# isort: off
import jaxcollab  # noqa: F401  (first: it sets the CPU XLA flag before jax is imported)
# isort: on

import argparse
import json
import os
import platform
from pathlib import Path

import jax
import numpy as np

from jaxcollab.studies import cmaes, study_file, tuning

RESULTS = Path(__file__).resolve().parent / "results"


def best_so_far(losses, worst, per_row):
    """Best feasible objective after each row (step or generation), and rollouts then."""
    best, out = np.inf, []
    for f, g in zip(losses, worst):
        ok = g <= 0
        if ok.any():
            best = min(best, float(np.min(f[ok])))
        out.append(best if np.isfinite(best) else None)
    return out, [per_row * (i + 1) for i in range(len(out))]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", type=Path, default=Path("tuning/mth_dth.toml"))
    ap.add_argument("--seeds", type=int, default=3, help="CMA-ES runs")
    ap.add_argument("--population", type=int, default=8)
    ap.add_argument("--sigma", type=float, default=0.5, help="CMA-ES's initial step in u")
    ap.add_argument("--set", action="append", default=[], help="SECTION.KEY=VALUE overrides")
    ap.add_argument("--json", type=Path, default=RESULTS / "tuner_comparison.json")
    args = ap.parse_args()
    cfg = study_file.override(study_file.load(args.config), args.set)
    study_file.use_dtype(cfg)
    t = cfg["tune"]
    prob = study_file.problem(cfg)
    names = tuple(t["params"])
    steps = int(t.get("steps", 25))
    K = len(next(iter(t["starts"].values())))
    S = prob.n_scenarios
    grad = tuning.tune(
        prob,
        names,
        t["starts"],
        steps=steps,
        learning_rate=float(t.get("learning_rate", 0.1)),
        rho=float(t.get("rho", tuning.RHO)),
    )
    g_best, g_rollouts = best_so_far(grad["loss"], grad["violation"], K * S)
    generations = max(1, steps * K // args.population)
    start = {n: float(v[0]) for n, v in t["starts"].items()}
    runs = []
    for seed in range(args.seeds):
        r = cmaes.cma_es(
            prob,
            names,
            start,
            generations=generations,
            population=args.population,
            sigma=args.sigma,
            rho=float(t.get("rho", tuning.RHO)),
            seed=seed,
        )
        best, rollouts = best_so_far(r["loss"], r["violation"], args.population * S)
        runs.append(
            {
                "seed": seed,
                "best_loss": r["best_loss"] if r["best_feasible"] else None,
                "best_params": r["best_params"],
                "best_so_far": best,
                "rollouts": rollouts,
                "seconds": r["seconds"],
            }
        )
    out = {
        "study": str(args.config),
        "params": list(names),
        "scenarios": S,
        "horizon_s": float(cfg["problem"]["duration"]),
        "dtype": str(prob.local.dtype),
        "budget_rollouts": steps * K * S,
        "gradient": {
            "starts": K,
            "steps": steps,
            "best_loss": grad["best_loss"] if grad["best_feasible"] else None,
            "best_params": grad["best_params"],
            "best_so_far": g_best,
            "rollouts": g_rollouts,
            "seconds": grad["seconds"],
        },
        "cma_es": {
            "population": args.population,
            "generations": generations,
            "sigma_u": args.sigma,
            "start": start,
            "runs": runs,
        },
        "device": f"{jax.devices()[0].platform}:{jax.devices()[0].device_kind}",
        "machine": f"{platform.machine()}, jax {jax.__version__}",
        "load_average_1min_at_end": os.getloadavg()[0],
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2) + "\n")
    plot(out, args.json.with_suffix(".png"))
    print(f"{'tuner':>14} {'best feasible objective':>24} {'rollouts':>9} {'seconds':>8}")
    fmt = lambda x: "none feasible" if x is None else f"{x:.5g}"
    print(
        f"{'gradient':>14} {fmt(out['gradient']['best_loss']):>24} {g_rollouts[-1]:9d} "
        f"{grad['seconds']:8.0f}"
    )
    for r in runs:
        print(
            f"{'CMA-ES ' + str(r['seed']):>14} {fmt(r['best_loss']):>24} {r['rollouts'][-1]:9d} "
            f"{r['seconds']:8.0f}"
        )
    print(f"wrote {args.json} and {args.json.with_suffix('.png')}")


def plot(out, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6))
    nan = lambda xs: [np.nan if x is None else x for x in xs]
    g = out["gradient"]
    ax.plot(g["rollouts"], nan(g["best_so_far"]), "k-o", ms=3, label="gradient (Adam, AL)")
    for r in out["cma_es"]["runs"]:
        ax.plot(
            r["rollouts"], nan(r["best_so_far"]), "-", alpha=0.8, label=f"CMA-ES seed {r['seed']}"
        )
    ax.set(
        xlabel="rollouts",
        ylabel="best feasible objective",
        title=f"{out['study']}: {', '.join(out['params'])}",
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    main()
