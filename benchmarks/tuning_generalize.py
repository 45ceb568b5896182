"""Do the tuned values generalize? The paper's values against each study's tuned ones
(their committed ``OUT.params.json``) on held-out scenarios of the study's generator and
on the Sec. IV-C experiment, on the kinematic and the MJX plant, under the study's and
the paper's rules (issue 17, items 3 and 7).

    PYTHONPATH=. python benchmarks/tuning_generalize.py [--held-out 256]
        [--studies tuning/mth_dth.toml tuning/thresholds.toml] [--plants kinematic mjx]
        [--held-out-plant mjx=64]
        [--tuned mth_dth=FILE] [--json benchmarks/results/tuning_generalize.json]

Writes ``benchmarks/results/tuning_generalize.json`` after every plant and set (a long
run that stops keeps what it did; ``--resume`` goes on from it, skipping the sets it
holds, where its studies (their whole configs), tuned values and sizes are the same;
it skips whole sets only). Per plant and set: each value set's objective, its
terms, whether every scenario meets the constraints (the base still during local work,
the margins), the first activation (IV-C: the base must wait for the end of the local
work, 12 s), and the local work's extremes (how far the held-out scenarios' and IV-C's
local work take the arm: the generator must cover IV-C's).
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
import jax.numpy as jnp
import numpy as np

from jaxcollab import ControllerParams, sim
from jaxcollab.studies import evaluation, metrics, study_file, tuning
from jaxcollab.studies.problem import OPERATOR_LOCAL_WORK_END

RESULTS = Path(__file__).resolve().parent / "results"


def local_extremes(prob, params):
    """Over the scenarios' local work: the smallest m, sigma_m and distance, the largest
    angular deviation (with the thresholds of ``params`` as they act there)."""
    rollout = sim.make_rollout(
        prob.robot,
        prob.config,
        prob.plant,
        base_period=prob.base_period,
        jit=False,
        record=metrics.record,
    )
    dtype = prob.local.dtype
    q0, qb0 = jnp.asarray(prob.robot.q_home, dtype), jnp.zeros(prob.robot.base.n, dtype)

    def one(scenario, local):
        d = rollout(params, scenario, q0, qb0).out.diag
        on = local > 0
        low = lambda x: jnp.min(jnp.where(on, x, jnp.inf))
        m, dist = d.measure("manipulability", "m"), d.measure("distance", "distance")
        return low(m), low(d.sigma_m), low(jnp.min(dist, axis=-1))

    m, s, dist = jax.jit(jax.vmap(one))(*prob.data)
    return {
        "manipulability_min": float(jnp.min(m)),
        "sigma_min": float(jnp.min(s)),
        "distance_min": float(jnp.min(dist)),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--studies",
        nargs="+",
        type=Path,
        default=[Path("tuning/mth_dth.toml"), Path("tuning/thresholds.toml")],
    )
    ap.add_argument("--held-out", type=int, default=256)
    ap.add_argument(
        "--held-out-plant",
        action="append",
        default=[],
        metavar="PLANT=N",
        help="held-out scenarios on PLANT instead (e.g. mjx=64: MJX takes 3.5x the kinematic plant)",
    )
    ap.add_argument("--plants", nargs="+", default=["kinematic", "mjx"])
    ap.add_argument("--set", action="append", default=[], help="SECTION.KEY=VALUE, every study")
    ap.add_argument(
        "--tuned",
        action="append",
        default=[],
        metavar="STUDY=FILE",
        help="a study's tuned values from FILE (default: its OUT.params.json), e.g. from a GPU run",
    )
    ap.add_argument("--json", type=Path, default=RESULTS / "tuning_generalize.json")
    ap.add_argument("--resume", action="store_true", help="go on from --json's sets")
    args = ap.parse_args()
    cfgs = {s.stem: study_file.override(study_file.load(s), args.set) for s in args.studies}
    for c in cfgs.values():
        study_file.use_dtype(c)
    first = next(iter(cfgs.values()))
    files = {k: Path(c["tune"]["out"] + ".params.json") for k, c in cfgs.items()}
    files |= {k: Path(v) for k, v in (t.split("=", 1) for t in args.tuned)}
    out = {
        "studies": {k: str(s) for k, s in zip(cfgs, args.studies)},
        "held_out": args.held_out,
        "held_out_plant": {k: int(v) for k, v in (t.split("=", 1) for t in args.held_out_plant)},
        "held_out_seed": int(first["tune"].get("held_out_seed", 1000)),
        "set": args.set,
        "configs": cfgs,
        "dtype": first["problem"].get("dtype", "float32"),
        "operator_local_work_end": OPERATOR_LOCAL_WORK_END,
        "tuned": {},
        "plants": {},
        "device": f"{jax.devices()[0].platform}:{jax.devices()[0].device_kind}",
        "machine": f"{platform.machine()}, jax {jax.__version__}",
    }
    done = json.loads(args.json.read_text()) if args.resume and args.json.exists() else None
    same = (
        "studies",
        "configs",
        "held_out",
        "held_out_plant",
        "held_out_seed",
        "set",
        "dtype",
        "device",
    )
    if done is not None and any(done.get(k) != out[k] for k in same):
        differ = [k for k in same if done.get(k) != out[k]]
        print(f"--resume: {args.json} is another run's ({differ} differ): starting afresh")
        done = None
    if done is not None:
        out["plants"] = done["plants"]
    for plant in args.plants:
        cfg = dict(first, problem=dict(first["problem"], plant=plant))
        train = study_file.problem(cfg)
        experiment = first["problem"].get("experiment", "operator")
        values = {"paper": ControllerParams.paper(experiment, dtype=train.local.dtype)}
        for name, c in cfgs.items():
            path = files[name]
            tuned = ControllerParams.load(path, dtype=train.local.dtype, config=train.config)
            values[name] = tuned
            out["tuned"][name] = {
                "file": str(path),
                "params": {n: float(np.asarray(tuned.flat()[n])) for n in c["tune"]["params"]},
            }
        n_held_out = out["held_out_plant"].get(plant, args.held_out)
        sets = {  # IV-C first: a run stopped during the held-out set keeps it
            "operator": tuning.operator_problem(train),
            "held_out": train.resample(out["held_out_seed"], n_held_out),
        }
        if done is not None and done["tuned"] and done["tuned"] != out["tuned"]:
            print(f"--resume: {args.json} holds other tuned values: starting afresh")
            done, out["plants"] = None, {}
        result = out["plants"].setdefault(plant, {})
        for set_name, s in sets.items():
            if done is not None and set_name in result:
                print(f"== {plant}, {set_name}: kept from {args.json}")
                continue
            start = time.perf_counter()
            ev = evaluation.compare({set_name: s}, values)[set_name]
            result[set_name] = {
                "evaluation": ev,
                "tuned_better": {
                    name: evaluation.verdict(
                        {set_name: ev}, t_local_end=OPERATOR_LOCAL_WORK_END, better=name
                    )
                    for name in cfgs
                },
                "local_work": local_extremes(s, values["paper"]),
                "scenarios": s.n_scenarios,
                "seconds": time.perf_counter() - start,
            }
            out["load_average_1min"] = os.getloadavg()[0]
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(out, indent=2) + "\n")
            print(
                f"== {plant}, {set_name} ({s.n_scenarios} scenarios, {result[set_name]['seconds']:.0f} s)"
            )
            for name in cfgs:
                print(f"-- {name} (tuned) against the paper's:")
                print(evaluation.table({set_name: ev}, ("paper", name)))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
