"""Evaluating parameter values on a problem: the objective and its terms, the
constraints scenario by scenario, the figures that say whether the base stayed still
during local work, side by side for the paper's and the tuned values and under the
study's and the paper's rules (:meth:`jaxcollab.studies.problem.Problem.paper_rules`).
"""

import jax
import numpy as np

from jaxcollab.params import admissible
from jaxcollab.studies import sweep
from jaxcollab.studies.problem import Problem


def evaluator(prob: Problem):
    """``(params, data) -> (objective, violations, metrics)``, jitted: one program for
    every problem that shares ``prob``'s robot, rules and objective (training and
    held-out sets, the operator), each passing its own ``data``."""

    def f(params, data):
        loss, m = prob.loss(params, data)
        return loss, prob.violations(m), m

    return jax.jit(f)


def report(prob: Problem, params, evaluate=None):
    """The objective of ``params`` on ``prob``, its terms (weight x mean metric), each
    constraint's worst value over the scenarios and how many scenarios violate it, and
    the base's travel during local work (worst and mean) and first activation (earliest
    and mean) [m, s]. ``evaluate``: :func:`evaluator` of a problem of the same rules."""
    loss, g, m = (evaluate or evaluator(prob))(params, prob.data)
    g, m = np.asarray(g), jax.tree.map(np.asarray, m)
    mean = {k: float(np.mean(v)) for k, v in m._asdict().items() if np.ndim(v) <= 1}
    constraints, col = {}, 0
    for c in prob.constraints:
        x = getattr(m, c.metric).reshape(g.shape[0], -1)
        worst = x.max(axis=0) if c.kind == "max" else x.min(axis=0)
        cols = g[:, col : col + x.shape[1]]
        col += x.shape[1]
        constraints[c.metric] = {
            c.kind: c.bound,
            "worst": worst.tolist() if worst.size > 1 else float(worst[0]),
            "violated": int(np.sum(np.any(cols > 0, axis=1))),
        }
    return {
        "loss": float(loss),
        "terms": {k: w * mean[k] for k, w in prob.weights.items()},
        "feasible": bool(np.all(g <= 0)),
        "constraints": constraints,
        "base_travel_local_max": float(np.max(m.base_travel_local)),
        "base_travel_local": mean["base_travel_local"],
        "t_activation_min": float(np.min(m.t_activation)),
        "t_activation": mean["t_activation"],
        "n_deactivations": mean["n_deactivations"],
    }


def compare(sets: dict, values: dict):
    """``{set: {rules: {name: report}}}`` for every problem of ``sets`` (sharing one
    robot, rules and objective) and every ``{name: params}`` of ``values``, under the
    study's rules and the paper's."""
    base = next(iter(sets.values()))
    out = {name: {} for name in sets}
    for rules, p in (("study", base), ("paper_rules", base.paper_rules())):
        evaluate = evaluator(p)
        for name, s in sets.items():
            out[name][rules] = {k: report(s, v, evaluate) for k, v in values.items()}
    return out


def verdict(evaluation, *, t_local_end=None, better="tuned", than="paper"):
    """Per set and rules: whether ``better`` is feasible, has the lower objective and
    (on the set ``operator``, with ``t_local_end``) both start the base no earlier
    than ``t_local_end`` [s]."""
    out = {}
    for name, by_rules in evaluation.items():
        for rules, r in by_rules.items():
            a, b = r[better], r[than]
            ok = a["feasible"] and a["loss"] < b["loss"]
            if name == "operator" and t_local_end is not None:
                ok = ok and min(a["t_activation_min"], b["t_activation_min"]) >= t_local_end
            out[f"{name}/{rules}"] = bool(ok)
    return out


def table(evaluation, names=("paper", "tuned")):
    """An evaluation (:func:`compare`) as a text table."""
    a, b = names
    lines = [
        f"{'set':>10} {'rules':>12} {'loss ' + a:>11} {'loss ' + b:>11} {'feasible':>9} "
        f"{'max base travel local':>22} {'first activation':>17}"
    ]
    for name, by_rules in evaluation.items():
        for rules, r in by_rules.items():
            ra, rb = r[a], r[b]
            feas = f"{'yes' if ra['feasible'] else 'no'}/{'yes' if rb['feasible'] else 'no'}"
            travel = f"{ra['base_travel_local_max'] * 1e3:.2f}/{rb['base_travel_local_max'] * 1e3:.2f} mm"
            act = f"{ra['t_activation_min']:.2f}/{rb['t_activation_min']:.2f} s"
            lines.append(
                f"{name:>10} {rules:>12} {ra['loss']:11.4g} {rb['loss']:11.4g} {feas:>9} "
                f"{travel:>22} {act:>17}"
            )
    return "\n".join(lines)


def scan_axes(prob: Problem, best: dict, scan=None, grid=None, num=9):
    """The one-parameter scans of the tuner's flatness report, per tuned name: its
    ``scan`` axis (``{name: {start, stop, num}}`` or a list), else the sweep's ``grid``
    axis, else ``num`` values over [0.5, 1.5] x the preset's; each extended at its own
    spacing until it covers ``best``, the tuned value, with a point either side."""
    own, sweep_axes = sweep.axes(scan or {}), sweep.axes(grid or {})
    flat = prob.params.flat()
    axes = {}
    for n, b in best.items():
        v = float(np.asarray(flat[n]).reshape(-1)[0])
        axis = np.asarray(own.get(n, sweep_axes.get(n, np.linspace(0.5 * v, 1.5 * v, num))), float)
        if axis.size > 1:
            step = float(np.min(np.diff(np.sort(axis))))
            lo = np.arange(axis.min() - step, b - step - 1e-12, -step)
            hi = np.arange(axis.max() + step, b + step + 1e-12, step)
            axis = np.sort(np.concatenate([lo, axis, hi]))
        axes[n] = axis
    return axes


def flatness(prob: Problem, best: dict, axes, evaluate, best_loss=None, *, progress=False):
    """How flat the objective is at ``best``: one-parameter scans (``axes``) through
    it, points inadmissible under the orderings left out, and the feasible points
    within 1 % of the best (:func:`jaxcollab.studies.sweep.near_best`). ``evaluate``:
    the sweep's evaluator of ``prob`` (:func:`jaxcollab.studies.study_file.evaluator`)."""
    points, line = sweep.lines(best, axes)
    n = len(line)
    flat = {
        k: np.broadcast_to(np.asarray(v), (n, *np.shape(v))) for k, v in prob.params.flat().items()
    }
    ok = np.asarray(jax.vmap(admissible)(prob.params.replace(**(flat | points))))
    points = {k: v[ok] for k, v in points.items()}
    results = sweep.run(evaluate, points, data=prob.data, progress=progress)
    out = sweep.near_best(
        points, results["loss"], results["violation"] <= 0, line=line[ok], best=best_loss
    )
    for k, p in out["params"].items():
        p["best"] = best[k]
    return out
