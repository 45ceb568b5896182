"""Sweeps and tuning runs described by a TOML file (``jaxcollab sweep|tune CONFIG``).

A config has a ``[problem]`` (what is simulated: :func:`jaxcollab.studies.tuning.reach_problem`'s
arguments, with ``[problem.controller]`` options and ``[problem.params]`` overrides),
a ``[loss]`` table of metric weights, and ``[sweep]`` and/or ``[tune]`` sections; see
``tuning/mth_dth.toml`` for every key. Errors in the file are reported by name.
"""

import json
import time
import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollab.errors import InvalidStudy
from jaxcollab.params import validate
from jaxcollab.studies import metrics, sweep, tuning

PROBLEM_KEYS = {
    "model",
    "experiment",
    "scenarios",
    "duration",
    "seed",
    "dtype",
    "controller",
    "params",
    "checkpoint",
}
SECTION_KEYS = {
    "sweep": {"chunk", "out", "grid", "samples", "ranges", "seed"},
    "tune": {"params", "starts", "steps", "learning_rate", "out"},
}


def load(path):
    """Read and check a study config; relative ``out`` paths stay as written."""
    try:
        cfg = tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise InvalidStudy(f"cannot read study config {path}: {e}") from None
    for section in ("problem", "loss"):
        if section not in cfg:
            raise InvalidStudy(f"{path}: missing the [{section}] section")
    unknown = set(cfg["problem"]) - PROBLEM_KEYS
    if unknown:
        raise InvalidStudy(
            f"{path}: unknown [problem] key(s) {sorted(unknown)}; expected {sorted(PROBLEM_KEYS)}"
        )
    for section, keys in SECTION_KEYS.items():
        unknown = set(cfg.get(section, {})) - keys
        if unknown:
            raise InvalidStudy(
                f"{path}: unknown [{section}] key(s) {sorted(unknown)}; expected {sorted(keys)}"
            )
    missing = {"params", "starts"} - set(cfg.get("tune", {"params": 0, "starts": 0}))
    if missing:
        raise InvalidStudy(f"{path}: [tune] needs {sorted(missing)}")
    try:
        metrics.check_weights(cfg["loss"])
    except KeyError as e:
        raise InvalidStudy(f"{path}: [loss] {e.args[0]}") from None
    return cfg


def check_points(prob, points):
    """Validate every sweep point on the host (:func:`jaxcollab.validate`), before
    anything compiles, so no point is silently evaluated with zero commands."""
    n = len(next(iter(points.values())))
    flat = {
        k: np.broadcast_to(np.asarray(v), (n, *np.shape(v))) for k, v in prob.params.flat().items()
    }
    flat |= {k: np.asarray(v) for k, v in points.items()}
    validate(prob.params.replace(**flat))


def problem(cfg) -> tuning.Problem:
    """The :class:`jaxcollab.studies.tuning.Problem` of a config's ``[problem]`` and ``[loss]``."""
    return tuning.reach_problem(cfg["loss"], **cfg["problem"])


def evaluator(prob: tuning.Problem):
    """``values -> {loss, metric: mean over scenarios}`` for :func:`jaxcollab.studies.sweep.run`."""

    def evaluate(values):
        loss, m = prob.loss(prob.params.replace(**values))
        return {"loss": loss, **{k: jnp.mean(v, axis=0) for k, v in m._asdict().items()}}

    return evaluate


def grid_points(section):
    """A grid from ``name = {start, stop, num}`` (linspace) or ``name = [values]``."""
    axes = {}
    for name, spec in section.items():
        if isinstance(spec, dict):
            try:
                axes[name] = np.linspace(spec["start"], spec["stop"], int(spec["num"]))
            except KeyError as e:
                raise InvalidStudy(
                    f"grid axis {name!r} needs start, stop and num; missing {e}"
                ) from None
        else:
            axes[name] = np.asarray(spec, float)
    return sweep.grid(**axes)


def run_sweep(cfg, out=None, *, devices=None, progress=True):
    """Run a config's ``[sweep]``: a ``grid`` table (see :func:`grid_points`) or
    ``samples`` + ``ranges`` (random); writes ``out``.npz/.json and, for a
    two-parameter grid, heat maps of the loss and the main metrics."""
    if "sweep" not in cfg:
        raise InvalidStudy("the config has no [sweep] section")
    s = cfg["sweep"]
    out = Path(out or s.get("out", "results/sweep"))
    if "grid" in s:
        points = grid_points(s["grid"])
    elif "ranges" in s:
        points = sweep.sample(
            s.get("seed", 0), int(s["samples"]), **{k: tuple(v) for k, v in s["ranges"].items()}
        )
    else:
        raise InvalidStudy("[sweep] needs a [sweep.grid] or [sweep.ranges] table")
    prob = problem(cfg)
    check_points(prob, points)
    start = time.perf_counter()
    results = sweep.run(
        evaluator(prob), points, chunk=int(s.get("chunk", 64)), devices=devices, progress=progress
    )
    seconds = time.perf_counter() - start
    best = int(np.nanargmin(results["loss"]))
    meta = {
        "config": cfg,
        "points": len(results["loss"]),
        "rollouts": len(results["loss"]) * prob.n_scenarios,
        "seconds": seconds,
        "best": {
            "loss": float(results["loss"][best]),
            **{k: float(v[best]) for k, v in points.items()},
        },
    }
    path = sweep.save(out, points, results, meta)
    plots = []
    if "grid" in s and len(points) == 2:
        x, y = list(points)
        for name in ("loss", "base_travel_local", "tracking_rms", "base_jerk_rms", "t_activation"):
            plots.append(
                sweep.heatmap(
                    out.parent / f"{out.name}_{name}.png",
                    points,
                    results[name],
                    x=x,
                    y=y,
                    title=name,
                    label=name,
                )
            )
    return path, meta, plots


def run_tune(cfg, out=None, *, progress=print):
    """Run a config's ``[tune]``: ``params`` (names), ``starts`` (``{name: [K values]}``),
    ``steps``, ``learning_rate``. Writes ``out/``: ``params.json`` (the best parameters,
    :meth:`ControllerParams.load` reads it), ``history.npz`` (loss and parameter values
    per step and start), ``loss.png`` and ``summary.json``, which also gives the loss of
    the preset's values and of the result under both rules of Algorithm 1. With several
    devices and S a multiple of their number, the scenarios are split over them."""
    if "tune" not in cfg:
        raise InvalidStudy("the config has no [tune] section")
    t = cfg["tune"]
    out = Path(out or t.get("out", "results/tune"))
    names = tuple(t["params"])
    prob = problem(cfg)
    if jax.device_count() > 1 and prob.n_scenarios % jax.device_count() == 0:
        prob = prob.shard()  # data-parallel over every device (of every host)
    result = tuning.tune(
        prob,
        names,
        t["starts"],
        steps=int(t.get("steps", 25)),
        learning_rate=float(t.get("learning_rate", 0.1)),
        progress=progress,
    )
    best = prob.params.replace(**result["best_params"])
    out.mkdir(parents=True, exist_ok=True)
    best.save(out / "params.json")
    np.savez(
        out / "history.npz",
        loss=result["loss"],
        **{f"param/{k}": v for k, v in result["params"].items()},
    )
    paper = prob.replace(config=dict(axis_distance="paper"))
    check = {  # the preset's values against the result, on both rules of Algorithm 1
        "loss_preset": float(prob.loss(prob.params)[0]),
        "loss_best": result["best_loss"],
        "paper_rules_loss_preset": float(paper.loss(prob.params)[0]),
        "paper_rules_loss_best": float(paper.loss(best)[0]),
    }
    summary = {k: result[k] for k in ("best_loss", "best_params", "rollouts", "seconds")}
    summary |= {"check": check, "config": cfg}
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
    _plot_tuning(out / "loss.png", result)
    return out, summary


def _plot_tuning(path, result):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(result["params"])
    fig, ax = plt.subplots(1, 1 + len(names), figsize=(4 * (1 + len(names)), 3.4))
    ax[0].plot(result["loss"])
    ax[0].set(xlabel="step", ylabel="loss", title="loss per start")
    for a, n in zip(ax[1:], names):
        a.plot(result["params"][n])
        a.set(xlabel="step", title=n)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
