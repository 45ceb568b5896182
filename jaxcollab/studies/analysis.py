"""Sensitivity of every metric to every tunable parameter at one point: forward-mode
derivatives (``jax.jacfwd``) of the scenario-mean metrics through the whole closed loop
(controller, plant, simulated hand), one tangent per parameter, all in one program.

:func:`sensitivity` reports ``d metric / d log p = p d metric / d p``: how much a
metric moves (in its own units) when a parameter grows by 100 %, linearized, so
parameters of any unit compare. :func:`central_differences` is the check (float64:
``tests/test_gradients.py``); ``axis_tol``, a tolerance, has none by design and is
left out (:data:`TOLERANCES`). The event figures (``t_activation``, counts) are piecewise
constant in the parameters and carry no derivative; they are left out (:data:`EVENTS`).
``jaxcollab analyze STUDY`` writes the table (:func:`table`) and a heat map
(:func:`heatmap`).
"""

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollab import linalg
from jaxcollab.studies.problem import Problem

EVENTS = ("t_activation", "n_activations", "n_deactivations", "ok")  # no derivative
#: Leaves that enter only through comparisons (a tolerance): no derivative by design.
TOLERANCES = ("axis_tol",)


def parameter_names(params):
    """Every scalar of every leaf, ``B[0]`` ... ``B[5]`` for vector leaves."""
    names = []
    for k, v in params.flat().items():
        if k in TOLERANCES:
            continue
        n = int(np.size(v))
        names += [k] if np.ndim(v) == 0 else [f"{k}[{i}]" for i in range(n)]
    return names


def _flatten(params):
    flat = {k: v for k, v in params.flat().items() if k not in TOLERANCES}
    x = jnp.concatenate([jnp.reshape(v, -1) for v in flat.values()])
    shapes = {k: np.shape(v) for k, v in flat.items()}

    def unflatten(x):
        out, i = {}, 0
        for k, shape in shapes.items():
            n = int(np.prod(shape, dtype=int))
            out[k] = jnp.reshape(x[i : i + n], shape)
            i += n
        return params.replace(**out)

    return x, unflatten


def metric_names(prob: Problem):
    """The metrics with a derivative, one name per value (``distance_min[k]`` per object)."""
    shapes = jax.eval_shape(lambda: prob.metrics(prob.params))
    names = []
    for k, v in shapes._asdict().items():
        if k in EVENTS:
            continue
        extra = int(np.prod(v.shape[1:], dtype=int))
        names += [k] if v.ndim == 1 else [f"{k}[{i}]" for i in range(extra)]
    return names


def _means(prob, unflatten):
    @linalg.full_precision
    def f(x, data):
        m = prob.metrics(unflatten(x), data)
        kept = [
            jnp.reshape(jnp.mean(v, axis=0), -1) for k, v in m._asdict().items() if k not in EVENTS
        ]
        return jnp.concatenate(kept)

    return f


def sensitivity(prob: Problem, params=None):
    """At ``params`` (default the problem's): ``{"metrics", "params", "value" (P,),
    "metric_value" (M,), "jacobian" (M, P) d metric / d p, "d_log" (M, P) p d
    metric / d p}`` of the scenario-mean metrics, by ``jax.jacfwd``."""
    params = prob.params if params is None else params
    x, unflatten = _flatten(params)
    f = _means(prob, unflatten)
    value = jax.jit(f)(x, prob.data)
    jac = jax.jit(jax.jacfwd(f))(x, prob.data)
    return _result(prob, params, x, value, jac)


def central_differences(prob: Problem, params=None, rel=1e-6):
    """The same Jacobian by central differences, step ``rel max(|p|, 1)`` (float64)."""
    params = prob.params if params is None else params
    x, unflatten = _flatten(params)
    f = jax.jit(_means(prob, unflatten))
    cols = []
    for i in range(x.shape[0]):
        h = rel * max(abs(float(x[i])), 1.0)
        cols.append((f(x.at[i].add(h), prob.data) - f(x.at[i].add(-h), prob.data)) / (2 * h))
    return _result(prob, params, x, f(x, prob.data), jnp.stack(cols, axis=1))


def _result(prob, params, x, value, jac):
    x, jac = np.asarray(x, float), np.asarray(jac, float)
    return {
        "metrics": metric_names(prob),
        "params": parameter_names(params),
        "value": x.tolist(),
        "metric_value": np.asarray(value, float).tolist(),
        "jacobian": jac.tolist(),
        "d_log": (jac * x[None, :]).tolist(),
    }


def table(result, metrics_shown=None, digits=3):
    """``p d metric / d p`` as text, one row per metric (its value first), one column
    per parameter whose row is not all zero."""
    d = np.asarray(result["d_log"])
    names, rows = result["params"], result["metrics"]
    keep = [j for j in range(len(names)) if np.any(d[:, j] != 0)]
    shown = [i for i, r in enumerate(rows) if metrics_shown is None or r in metrics_shown]
    w = max(9, digits + 7)
    head = f"{'metric':>22} {'value':>{w}} " + " ".join(f"{names[j]:>{w}}" for j in keep)
    lines = [head]
    for i in shown:
        vals = " ".join(f"{d[i, j]:{w}.{digits}g}" for j in keep)
        lines.append(f"{rows[i]:>22} {result['metric_value'][i]:{w}.{digits}g} {vals}")
    return "\n".join(lines)


def heatmap(path, result, metrics_shown=None):
    """``p d metric / d p``, each row divided by its largest magnitude (sign kept):
    which parameter moves which metric, and which way. Writes ``path`` (png)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = np.asarray(result["d_log"])
    rows = [
        i for i, r in enumerate(result["metrics"]) if metrics_shown is None or r in metrics_shown
    ]
    cols = [j for j in range(d.shape[1]) if np.any(d[rows, j] != 0)]
    z = d[np.ix_(rows, cols)]
    scale = np.max(np.abs(z), axis=1, keepdims=True)
    z = np.where(scale > 0, z / np.where(scale > 0, scale, 1), 0)
    fig, ax = plt.subplots(figsize=(1.0 + 0.55 * len(cols), 1.0 + 0.38 * len(rows)))
    im = ax.imshow(z, cmap="RdBu_r", vmin=-1, vmax=1, aspect="auto")
    ax.set_xticks(range(len(cols)), [result["params"][j] for j in cols], rotation=60, ha="right")
    ax.set_yticks(range(len(rows)), [result["metrics"][i] for i in rows])
    fig.colorbar(im, ax=ax, label="p d metric / d p, per row / its largest")
    ax.set_title("sensitivity of each metric to each parameter")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def default_metrics(prob: Problem):
    """The metrics worth a row: the objective's and the constraints', then the rest
    of :class:`jaxcollab.studies.metrics.Metrics` in order."""
    first = list(prob.weights) + [c.metric for c in prob.constraints]
    names = metric_names(prob)
    base = lambda n: n.split("[")[0]
    ordered = [n for f in first for n in names if base(n) == f]
    return list(dict.fromkeys(ordered + [n for n in names if n not in ordered]))
