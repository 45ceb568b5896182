"""What float32 round-off does to the study's objective on the Sec. IV-C operator: the
objective and its terms for the paper's and the tuned values in float32 and float64,
each in two programs that compute the same thing (one evaluator call, and a sweep of
4 copies of the point), and the 1 kHz second differences of the signals from the TCP's
position to the base's command in both precisions (the paper's values); and the
objective in float32 with the GPU's singular values (``"jacobi"``, the plain-jnp
one-sided Jacobi SVD) run here. Writes ``benchmarks/results/float32_noise.json``.

    python benchmarks/float32_noise.py [--study tuning/mth_dth.toml]
"""

# isort: off
import jaxcollab  # noqa: F401  (first: it sets the CPU XLA flag before jax is imported)

# isort: on
import argparse
import json

import jax
import jax.numpy as jnp
import numpy as np
from _common import RESULTS, machine, write_json

jax.config.update("jax_enable_x64", True)


def problems(study, dtype, singular_values=None):
    from jaxcollab.studies import study_file, tuning

    cfg = study_file.load(study)
    cfg["problem"]["dtype"] = dtype
    if singular_values:
        cfg["problem"].setdefault("controller", {})["singular_values"] = singular_values
    return tuning.operator_problem(study_file.problem(cfg))


def objectives(op, values):
    """``{name: {program: {"loss", "metrics": {metric: scenario mean}}}}`` at each
    ``{name: {param: value}}`` (the metrics unweighted: ``summary.json``'s terms are
    weight x metric)."""
    from jaxcollab.studies import evaluation, study_file, sweep

    ev = evaluation.evaluator(op)
    out = {}
    for name, v in values.items():
        loss, _, m = ev(op.params.replace(**v), op.data)
        metrics = {k: float(getattr(m, k)[0]) for k in op.weights}
        rows = {"evaluator": {"loss": float(loss), "metrics": metrics}}
        points = {k: np.full(4, x) for k, x in v.items()}
        r = sweep.run(study_file.evaluator(op), points, chunk=4, data=op.data, progress=False)
        metrics = {k: float(np.ravel(r[k])[0]) for k in op.weights}
        rows["sweep of 4"] = {"loss": float(np.ravel(r["loss"])[0]), "metrics": metrics}
        out[name] = rows
    return out


def signals(op):
    """1 kHz second-difference RMS, outside local work, of the chain from the TCP's
    position to the base's command (the paper's values)."""
    from jaxcollab import sim

    scenario, local = op.data
    rollout = sim.make_rollout(op.robot, op.config, op.plant, base_period=op.base_period)
    dtype = local.dtype
    q0, qb0 = jnp.asarray(op.robot.q_home, dtype), jnp.zeros(3, dtype)
    t = rollout(op.params, jax.tree.map(lambda x: x[0], scenario), q0, qb0)
    d = t.out.diag
    chain = {
        "p_tcp_world [m]": t.p_tcp_world,
        "hand's TCP velocity (the plant's rates) [m/s]": t.twist_tcp_world[:, :3],
        "hand's force [N]": t.h_ext[:, :3],
        "xdot, Eq. 2 [m/s]": d.xdot[:, :3],
        "sigma_m, Eq. 9": d.sigma_m,
        "a [-]": t.out.a,
        "xdot_base [m/s]": t.out.xdot_base,
    }
    w = np.asarray(1 - local[0])[1:-1] > 0  # sample j + 1: the centre of difference j
    out = {}
    if dtype == np.float64:  # what float32 positions would do to the hand's velocity
        p = np.asarray(t.p_tcp_world, float)
        rounded = np.diff(p.astype(np.float32).astype(float), axis=0) - np.diff(p, axis=0)
        v = rounded[:-1] / op.config.ts  # the velocity at sample j + 1
        key = "hand's TCP velocity error from positions rounded to float32 [m/s] (RMS)"
        out[key] = float(np.sqrt(np.mean(np.sum(v**2, axis=1)[w])))
    for k, x in chain.items():
        x = np.asarray(x, float).reshape(x.shape[0], -1)
        out[k] = float(np.sqrt(np.mean(np.sum(np.diff(x, 2, axis=0)[w] ** 2, axis=1))))
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", default="tuning/mth_dth.toml")
    args = parser.parse_args(argv)
    from jaxcollab.studies import study_file

    root = RESULTS.parent.parent  # the study's paths are the repository root's
    study = root / args.study
    out = study_file.load(study)["tune"]["out"]
    tuned = json.loads((root / (out + ".summary.json")).read_text())["best_params"]
    result = {"study": args.study, "tuned_from": out + ".summary.json", "tuned": tuned}
    result |= {"machine": machine(), "dtypes": {}}
    for dtype in ("float32", "float64"):
        op = problems(study, dtype)
        paper = {k: float(op.params.flat()[k]) for k in tuned}
        result["dtypes"][dtype] = {
            "objective": objectives(op, {"paper": paper, "tuned": tuned}),
            "second_difference_rms": signals(op),
        }
    result["paper"] = paper
    gpu = objectives(problems(study, "float32", "jacobi"), {"paper": paper, "tuned": tuned})
    result["float32_gpu_method"] = {"singular_values": "jacobi", "objective": gpu}
    o32, o64 = (result["dtypes"][d]["objective"] for d in ("float32", "float64"))
    better = lambda o: all(o["tuned"][p]["loss"] < o["paper"][p]["loss"] for p in o["tuned"])
    result["float32_vs_float64"] = {}  # issue 17: 1 % in the objective, the same verdict
    for key, o in (("float32", o32), ("float32_gpu_method", gpu)):
        rel = {
            name: {prog: o[name][prog]["loss"] / o64[name][prog]["loss"] - 1 for prog in o[name]}
            for name in o
        }
        result["float32_vs_float64"][key] = {
            "relative": rel,
            "within_1pct": all(abs(x) < 0.01 for r in rel.values() for x in r.values()),
            "tuned_better": better(o),
        }
    result["float32_vs_float64"]["tuned_better_float64"] = better(o64)
    write_json(RESULTS / "float32_noise.json", result)
    print(machine())
    print(f"IV-C objective (paper {paper}, tuned {tuned}):")
    print(f"{'dtype':16s} {'program':12s} {'paper':>8s} {'tuned':>8s}")
    rows = {d: r["objective"] for d, r in result["dtypes"].items()}
    rows["float32, jacobi"] = gpu
    for dtype, o in rows.items():
        for prog in ("evaluator", "sweep of 4"):
            print(
                f"{dtype:16s} {prog:12s} {o['paper'][prog]['loss']:8.4f} {o['tuned'][prog]['loss']:8.4f}"
            )
    for key, c in result["float32_vs_float64"].items():
        print(f"{key}: {c}")
    print("1 kHz second differences (RMS outside local work), paper's values:")
    r32, r64 = (result["dtypes"][d]["second_difference_rms"] for d in ("float32", "float64"))
    print(f"{'signal':55s} {'float32':>10s} {'float64':>10s} {'ratio':>6s}")
    for k in r64:
        if k in r32:
            print(f"{k:55s} {r32[k]:10.3g} {r64[k]:10.3g} {r32[k] / r64[k]:6.2f}")
        else:
            print(f"{k:55s} {'-':>10s} {r64[k]:10.3g}")
    print(f"wrote {RESULTS / 'float32_noise.json'}")


if __name__ == "__main__":
    main()
