"""Eq. (21) under the paper's rule and under its confirmation, on the Sec. IV-C operator:
how many ramps start (on vx, vy, wz, any constraint), from when, the largest jump of
``a`` in one sample, the events, the paper's instants, and ``Metrics``' events on the
same trajectory. Writes ``benchmarks/results/eq21_confirmation.json``.

    python benchmarks/eq21_confirmation.py --plant kinematic mjx
"""

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
CONFIRM = {"paper": 0.0, "default": None}  # [s] deactivation_confirm (None: the default)


def one(plant, confirm):
    from jaxcollab.studies import experiments, metrics

    start = time.perf_counter()
    r = experiments.run("operator", plant=plant, deactivation_confirm=confirm)
    seconds = time.perf_counter() - start
    ramping = r.traj.out.diag.ramping[:, :, experiments.SPLIT].any(axis=(1, 2))
    starts = np.flatnonzero(np.diff(np.r_[0, ramping.astype(int)]) == 1)
    m = metrics.evaluate(experiments.load_robot(experiments.MODEL), r.traj, r.config.ts)
    return experiments._rounded(
        {
            "deactivation_confirm_s": r.config.deactivation_confirm,
            "ramp_starts": int(starts.size),
            "first_ramp_start_s": float(r.t[starts[0]]) if starts.size else None,
            "a_max_jump": experiments.a_max_jump(r),
            "activations": r.events["activations"],
            "deactivations": r.events["deactivations"],
            "instants": r.instants,
            "metrics": {
                "t_activation": float(m.t_activation),
                "n_activations": int(m.n_activations),
                "n_deactivations": int(m.n_deactivations),
            },
            "seconds": seconds,
        }
    )


def main(argv=None):
    from jaxcollab.studies.experiments import PLANTS

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plant", nargs="+", choices=list(PLANTS), default=["kinematic"])
    args = parser.parse_args(argv)
    path = RESULTS / "eq21_confirmation.json"
    rows = json.loads(path.read_text())["plants"] if path.exists() else {}
    for plant in args.plant:
        rows[plant] = {rule: one(plant, c) for rule, c in CONFIRM.items()}
        _write(path, rows)
        for rule, x in rows[plant].items():
            print(
                f"{plant:9s} {rule:7s} confirm={x['deactivation_confirm_s']} s: "
                f"{x['ramp_starts']} ramp starts (first {x['first_ramp_start_s']} s), "
                f"max jump {x['a_max_jump']:.6f}, activations {x['activations']}, "
                f"deactivations {x['deactivations']}, metrics {x['metrics']}"
            )
    return 0


def _write(path, rows):
    """The results so far (a plant rerun replaces its rows; the others are kept)."""
    import jax

    from jaxcollab import presets

    data = {
        "command": "python benchmarks/eq21_confirmation.py --plant " + " ".join(rows),
        "dtype": str(jax.numpy.result_type(float)),
        "machine": f"{platform.processor() or platform.machine()}, {jax.default_backend()}",
        "load_average_1min": round(os.getloadavg()[0], 2),
        "paper_instants": dict(presets.get("operator").paper_instants),
        "plants": rows,
    }
    path.write_text(json.dumps(data, indent=1) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    sys.exit(main())
