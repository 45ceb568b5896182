"""Sweeps and tuning runs described by a TOML file (``jaxcollab sweep|tune CONFIG``).

A config has a ``[problem]`` (what is simulated: :func:`jaxcollab.studies.tuning.reach_problem`'s
arguments, with ``[problem.controller]`` options and ``[problem.params]`` overrides),
a ``[loss]`` table of metric weights, and ``[sweep]`` and/or ``[tune]`` sections; see
``tuning/mth_dth.toml`` for every key. Errors in the file are reported by name.
"""

import copy
import json
import os
import time
import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollab.errors import InvalidStudy, read_file
from jaxcollab.params import ControllerParams, validate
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
    "generator",
}
SECTION_KEYS = {
    "sweep": {"chunk", "out", "grid", "samples", "ranges", "seed"},
    "tune": {
        "params",
        "starts",
        "steps",
        "learning_rate",
        "out",
        "chunk",
        "held_out",
        "held_out_seed",
        "operator",
    },
}


def load(path):
    """Read and check a study config; relative ``out`` paths stay as written."""
    return check(read_file(path, tomllib.loads, "TOML", "the study", InvalidStudy), path)


def check(cfg, path="the study"):
    """Check a study config's sections and keys (``path`` names it in errors)."""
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


def override(cfg, settings):
    """``cfg`` with ``SECTION.KEY=VALUE`` settings applied (VALUE in TOML syntax, a bare
    word taken as a string), checked again; e.g. ``problem.scenarios=1024``."""
    cfg = copy.deepcopy(cfg)
    for setting in settings or ():
        key, sep, text = setting.partition("=")
        if not sep or not key.strip():
            raise InvalidStudy(f"--set needs SECTION.KEY=VALUE, got {setting!r}")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()
        *tables, leaf = key.strip().split(".")
        node = cfg
        for t in tables:
            node = node.setdefault(t, {})
            if not isinstance(node, dict):
                raise InvalidStudy(f"--set {setting!r}: {t!r} is not a table")
        node[leaf] = value
    return check(cfg, "the study (with --set)")


def distributed(coordinator=None, num_processes=None, process_id=None):
    """Join a ``jax.distributed`` run (before anything runs on a device) when a
    coordinator is given, here or as ``JAX_COORDINATOR_ADDRESS`` (with
    ``JAX_NUM_PROCESSES`` and ``JAX_PROCESS_ID``; unset ones are left to JAX's cluster
    detection, e.g. SLURM's). Returns whether this is a multi-process run."""
    env = os.environ
    coordinator = coordinator or env.get("JAX_COORDINATOR_ADDRESS")
    if num_processes is None and env.get("JAX_NUM_PROCESSES"):
        num_processes = int(env["JAX_NUM_PROCESSES"])
    if process_id is None and env.get("JAX_PROCESS_ID"):
        process_id = int(env["JAX_PROCESS_ID"])
    if coordinator is None and num_processes is None and process_id is None:
        return False
    if not jax.distributed.is_initialized():
        jax.distributed.initialize(coordinator, num_processes, process_id)
    return jax.process_count() > 1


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
    try:
        return tuning.reach_problem(cfg["loss"], **cfg["problem"])
    except ValueError as e:
        raise InvalidStudy(f"[problem]: {e}") from None


def _chunk(value):
    if value == "auto" or (isinstance(value, int) and value > 0):
        return value
    raise InvalidStudy(f'chunk must be "auto" or a positive integer, got {value!r}')


def evaluator(prob: tuning.Problem):
    """``(values, data=None) -> {loss, metric: mean over scenarios}`` for
    :func:`jaxcollab.studies.sweep.run` (pass ``data=prob.data``)."""

    def evaluate(values, data=None):
        loss, m = prob.loss(prob.params.replace(**values), data)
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
        evaluator(prob),
        points,
        chunk=_chunk(s.get("chunk", "auto")),
        data=prob.data,
        devices=devices,
        progress=progress,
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
    if jax.process_index() != 0:  # every process has the results; one writes them
        return out.with_suffix(".npz"), meta, []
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
    ``steps``, ``learning_rate``, ``chunk``. Writes ``out/``: ``params.json`` (the best
    parameters and the controller rules they were tuned under; :meth:`ControllerParams.load`
    reads it), ``history.npz`` (loss and parameter values per step and start),
    ``loss.png`` and ``summary.json``, whose ``evaluation`` gives the loss and its terms
    for the paper's values and the tuned ones on the training scenarios, on
    ``held_out`` other scenarios of the same generator (seed ``held_out_seed``) and on
    the Sec. IV-C experiment (``operator``), under the study's rules and the paper's
    Algorithm 1. With several devices and S a multiple of their number, the scenarios
    are split over them (every process of a ``jax.distributed`` run takes part;
    process 0 writes)."""
    if "tune" not in cfg:
        raise InvalidStudy("the config has no [tune] section")
    t = cfg["tune"]
    out = Path(out or t.get("out", "results/tune"))
    names = tuple(t["params"])
    prob = problem(cfg)
    train = prob
    if jax.device_count() > 1 and prob.n_scenarios % jax.device_count() == 0:
        prob = prob.shard()  # data-parallel over every device (of every host)
    result = tuning.tune(
        prob,
        names,
        t["starts"],
        steps=int(t.get("steps", 25)),
        learning_rate=float(t.get("learning_rate", 0.1)),
        progress=progress if jax.process_index() == 0 else None,
        chunk=_chunk(t.get("chunk", "auto")),
    )
    best = prob.params.replace(**result["best_params"])
    paper = ControllerParams.paper(cfg["problem"].get("experiment", "operator"))
    paper = prob.params.replace(**{n: paper.flat()[n] for n in names})
    sets = {"training": train}
    held_out = int(t.get("held_out", 16))
    if held_out:
        seed = int(t.get("held_out_seed", int(cfg["problem"].get("seed", 0)) + 1000))
        sets["held_out"] = train.resample(seed, held_out)
    if t.get("operator", True):
        sets["operator"] = tuning.operator_problem(train)
    evaluation = {
        name: {
            rules: {"paper": report(p, paper), "tuned": report(p, best)}
            for rules, p in (
                ("study", s),
                ("paper_rules", s.replace(config=dict(axis_distance="paper"))),
            )
        }
        for name, s in sets.items()
    }
    summary = {k: result[k] for k in ("best_loss", "best_params", "rollouts", "seconds", "chunk")}
    summary |= {
        "paper_params": {n: float(paper.flat()[n]) for n in names},
        "scenarios": {k: v.n_scenarios for k, v in sets.items()},
        "evaluation": evaluation,
        "device": f"{jax.devices()[0].platform}:{jax.devices()[0].device_kind}",
        "devices": jax.device_count(),
        "processes": jax.process_count(),
        "config": cfg,
    }
    if jax.process_index() != 0:
        return out, summary
    out.mkdir(parents=True, exist_ok=True)
    best.save(out / "params.json", config=prob.config)
    np.savez(
        out / "history.npz",
        loss=result["loss"],
        **{f"param/{k}": v for k, v in result["params"].items()},
    )
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
    _plot_tuning(out / "loss.png", result)
    return out, summary


def report(prob: tuning.Problem, params):
    """The loss of ``params`` on ``prob``, its terms (weight x mean metric) and the
    figures that say whether the base stayed still while the operator worked locally."""
    loss, m = jax.jit(prob.loss)(params, prob.data)
    mean = {k: float(np.mean(v)) for k, v in m._asdict().items() if np.ndim(v) <= 1}
    return {
        "loss": float(loss),
        "terms": {k: w * mean[k] for k, w in prob.weights.items()},
        "base_travel_local": mean["base_travel_local"],
        "t_activation": mean["t_activation"],
        "n_deactivations": mean["n_deactivations"],
    }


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


def evaluation_table(summary):
    """The ``evaluation`` of :func:`run_tune`'s summary as a text table."""
    lines = [
        f"{'set':>10} {'rules':>12} {'loss paper':>11} {'loss tuned':>11} "
        f"{'base local paper':>16} {'base local tuned':>16}"
    ]
    for name, by_rules in summary["evaluation"].items():
        for rules, r in by_rules.items():
            lines.append(
                f"{name:>10} {rules:>12} {r['paper']['loss']:11.5g} {r['tuned']['loss']:11.5g} "
                f"{r['paper']['base_travel_local']:15.4f}m {r['tuned']['base_travel_local']:15.4f}m"
            )
    return "\n".join(lines)
