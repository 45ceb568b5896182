"""Sweeps and tuning runs described by a TOML file (``jaxcollab sweep|tune CONFIG``).

A config has a ``[problem]`` (what is simulated: :func:`jaxcollab.studies.tuning.reach_problem`'s
arguments, with ``[problem.controller]`` options and ``[problem.params]`` overrides),
a ``[loss]`` table of metric weights (the objective), a ``[constraints]`` table (what
every scenario must meet), and ``[sweep]`` and/or ``[tune]`` sections; see
``tuning/mth_dth.toml`` for every key (and ``load`` for ``extends``). Errors in the
file are reported by name.
"""

import copy
import json
import time
import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollab.constraints import with_builtins
from jaxcollab.errors import InvalidStudy, read_file
from jaxcollab.params import ControllerParams, validate
from jaxcollab.studies import evaluation, metrics, sweep, tuning
from jaxcollab.studies.problem import OPERATOR_LOCAL_WORK_END, Constraint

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
    "plant",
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
        "rho",
        "scan",
    },
}
TOP_SECTIONS = {"problem", "loss", "constraints", "sweep", "tune"}
#: What ``extends`` carries over: the problem, not the runs ([sweep], [tune] and their outs).
SHARED_SECTIONS = ("problem", "loss", "constraints")


def load(path):
    """Read and check a study config; relative ``out`` paths stay as written.

    A top-level ``extends = "OTHER.toml"`` (relative to this file) starts from OTHER's
    [problem], [loss] and [constraints], and this file's keys replace theirs: a
    ``[problem.params]`` or ``[problem.generator]`` key only that value, a [loss] or
    [constraints] entry that entry whole. [sweep] and [tune] are never taken: they are
    this file's own."""
    return check(_read(Path(path), ()), path)


def _read(path, chain):
    """The config at ``path`` with its ``extends`` resolved (``chain``: the files that
    extend it, for the error on a cycle)."""
    cfg = read_file(path, tomllib.loads, "TOML", "the study", InvalidStudy)
    base = cfg.pop("extends", None)
    if base is None:
        return cfg
    if not isinstance(base, str) or not base:
        raise InvalidStudy(f"{path}: extends must be a study file's name, got {base!r}")
    chain = (*chain, path.resolve())
    base = (path.parent / base).resolve()
    if base in chain:
        cycle = " -> ".join(str(f) for f in (*chain[chain.index(base) :], base))
        raise InvalidStudy(f"{path}: extends form a cycle: {cycle}")
    try:
        parent = _read(base, chain)
    except InvalidStudy as e:
        raise InvalidStudy(f"{path}: extends {base}: {e}") from None
    for section in SHARED_SECTIONS:
        if section in parent:
            cfg[section] = _merged(parent[section], cfg.get(section, {}), section == "problem")
    return cfg


def _merged(base: dict, over: dict, deep: bool) -> dict:
    """``base`` with ``over``'s keys; with ``deep``, sub-tables merged one level too."""
    out = dict(base)
    for k, v in over.items():
        both = deep and isinstance(v, dict) and isinstance(base.get(k), dict)
        out[k] = base[k] | v if both else v
    return out


def check(cfg, path="the study"):
    """Check a study config's sections and keys (``path`` names it in errors)."""
    for section in ("problem", "loss"):
        if section not in cfg:
            raise InvalidStudy(f"{path}: missing the [{section}] section")
    unknown = set(cfg) - TOP_SECTIONS
    if unknown:
        raise InvalidStudy(
            f"{path}: unknown section(s) {sorted(unknown)}; expected some of {sorted(TOP_SECTIONS)}"
        )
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
    except InvalidStudy as e:
        raise InvalidStudy(f"{path}: [loss] {e.args[0]}") from None
    for name, spec in cfg.get("constraints", {}).items():
        try:
            Constraint.parse(name, spec if isinstance(spec, dict) else {})
        except ValueError as e:
            raise InvalidStudy(f"{path}: [constraints] {e.args[0]}") from None
    if "tune" in cfg:
        seed = int(cfg["problem"].get("seed", 0))
        held = int(cfg["tune"].get("held_out_seed", seed + 1000))
        if int(cfg["tune"].get("held_out", 16)) and held == seed:
            raise InvalidStudy(
                f"{path}: [tune] held_out_seed {held} equals [problem] seed: the held-out "
                "scenarios would be the first training ones"
            )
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


def check_points(prob, points):
    """Validate every sweep point on the host (:func:`jaxcollab.validate`), before
    anything compiles, so no point is silently evaluated with zero commands."""
    validate(_broadcast(prob, points))


def _broadcast(prob, points):
    """``prob.params`` with a leading axis of the N points (the points' values set)."""
    n = len(next(iter(points.values())))
    flat = {
        k: np.broadcast_to(np.asarray(v), (n, *np.shape(v))) for k, v in prob.params.flat().items()
    }
    flat |= {k: np.asarray(v) for k, v in points.items()}
    return prob.params.replace(**flat)


def use_dtype(cfg):
    """Turn on JAX's float64 if the study's ``[problem] dtype`` asks for it (the CLI
    calls this before it makes any array; in your own code, enable it yourself)."""
    if cfg["problem"].get("dtype") == "float64":
        jax.config.update("jax_enable_x64", True)


def problem(cfg) -> tuning.Problem:
    """The :class:`jaxcollab.studies.tuning.Problem` of a config's ``[problem]`` and ``[loss]``."""
    try:
        return tuning.reach_problem(
            cfg["loss"], **cfg["problem"], constraints=cfg.get("constraints")
        )
    except ValueError as e:
        raise InvalidStudy(f"[problem]: {e}") from None


def _chunk(value):
    if value == "auto" or (isinstance(value, int) and value > 0):
        return value
    raise InvalidStudy(f'chunk must be "auto" or a positive integer, got {value!r}')


def evaluator(prob: tuning.Problem):
    """``(values, data=None) -> {loss, violation, infeasible, metric: mean over
    scenarios}`` for :func:`jaxcollab.studies.sweep.run` (pass ``data=prob.data``):
    ``violation`` the largest constraint violation over scenarios (feasible where
    ``<= 0``), ``infeasible`` how many scenarios violate a constraint."""

    def evaluate(values, data=None):
        loss, m = prob.loss(prob.params.replace(**values), data)
        g = prob.violations(m)
        worst = jnp.max(g, axis=1) if g.shape[1] else jnp.full(g.shape[0], -jnp.inf, g.dtype)
        means = {k: jnp.mean(v, axis=0) for k, v in m._asdict().items()}
        return {
            "loss": loss,
            "violation": jnp.max(worst),
            "infeasible": jnp.sum(worst > 0),
            **means,
        }

    return evaluate


def grid_points(section):
    """A grid from ``name = {start, stop, num}`` (linspace) or ``name = [values]``."""
    return sweep.grid(**sweep.axes(section))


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
    feasible = results["violation"] <= 0
    flat = sweep.near_best(points, results["loss"], feasible)
    meta = {
        "config": cfg,
        "points": len(results["loss"]),
        "rollouts": len(results["loss"]) * prob.n_scenarios,
        "seconds": seconds,
        "feasible_points": int(feasible.sum()),
        "best": {"loss": flat["loss"], **{k: v["best"] for k, v in flat["params"].items()}},
        "flatness": flat,
    }
    if jax.process_index() != 0:  # every process has the results; one writes them
        return sweep.npz_path(out), meta, []
    path = sweep.save(out, points, results, meta)
    plots = []
    if "grid" in s and len(points) == 2:
        x, y = list(points)
        shown = ("loss", "violation", "base_travel_local", *prob.weights, "t_activation")
        for name in dict.fromkeys(shown):
            plots.append(
                sweep.heatmap(
                    out.parent / f"{out.name}_{name}.png",
                    points,
                    results[name],
                    x=x,
                    y=y,
                    title=name,
                    label=name,
                    feasible=feasible,
                )
            )
    return path, meta, plots


def run_tune(cfg, out=None, *, progress=print):
    """Run a config's ``[tune]``: ``params`` (names), ``starts`` (``{name: [K values]}``),
    ``steps``, ``learning_rate``, ``rho`` (the augmented Lagrangian's penalty),
    ``chunk``. Writes, for ``out = PATH``: ``PATH.params.json`` (the best feasible
    parameters and the controller rules they were tuned under;
    :meth:`ControllerParams.load` reads it), ``PATH.history.npz`` (objective, worst
    violation and parameter values per step and start), ``PATH.png`` and
    ``PATH.summary.json``: the best point with how flat the objective is there
    (:func:`jaxcollab.studies.evaluation.flatness`), and an ``evaluation`` of the paper's values and the tuned ones
    on the training scenarios, on ``held_out`` other scenarios of the same generator
    (seed ``held_out_seed``, never the training seed) and on the Sec. IV-C experiment
    (``operator``), under the study's rules and the paper's
    (:func:`jaxcollab.studies.evaluation.compare`). With several devices and S a
    multiple of their number, the scenarios are split over them (every process of a
    ``jax.distributed`` run takes part; process 0 writes)."""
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
        rho=float(t.get("rho", tuning.RHO)),
        progress=progress if jax.process_index() == 0 else None,
        chunk=_chunk(t.get("chunk", "auto")),
    )
    best = prob.params.replace(**result["best_params"])
    paper = ControllerParams.paper(
        cfg["problem"].get("experiment", "operator"),
        constraints=with_builtins(prob.config.constraints),
    )
    paper = prob.params.replace(**{n: paper.flat()[n] for n in names})
    axes = evaluation.scan_axes(
        train, result["best_params"], t.get("scan", {}), cfg.get("sweep", {}).get("grid", {})
    )
    flat = evaluation.flatness(
        train, result["best_params"], axes, evaluator(train), result["best_loss"]
    )
    sets = {"training": train}
    held_out = int(t.get("held_out", 16))
    if held_out:
        seed = int(t.get("held_out_seed", int(cfg["problem"].get("seed", 0)) + 1000))
        sets["held_out"] = train.resample(seed, held_out)
    if t.get("operator", True):
        sets["operator"] = tuning.operator_problem(train)
    ev = evaluation.compare(sets, {"paper": paper, "tuned": best})
    keys = ("best_loss", "best_params", "best_feasible", "best_violation", "rollouts")
    summary = {k: result[k] for k in (*keys, "seconds", "chunk")}
    summary |= {
        "flatness": flat,
        "paper_params": {n: float(paper.flat()[n]) for n in names},
        "scenarios": {k: v.n_scenarios for k, v in sets.items()},
        "evaluation": ev,
        "tuned_better": evaluation.verdict(ev, t_local_end=OPERATOR_LOCAL_WORK_END),
        "operator_local_work_end": OPERATOR_LOCAL_WORK_END,
        "device": f"{jax.devices()[0].platform}:{jax.devices()[0].device_kind}",
        "devices": jax.device_count(),
        "processes": jax.process_count(),
        "config": cfg,
    }
    if jax.process_index() != 0:
        return out, summary
    out.parent.mkdir(parents=True, exist_ok=True)
    best.save(_beside(out, ".params.json"), config=prob.config)
    np.savez(
        _beside(out, ".history.npz"),
        loss=result["loss"],
        violation=result["violation"],
        **{f"param/{k}": v for k, v in result["params"].items()},
    )
    _beside(out, ".summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    _plot_tuning(_beside(out, ".png"), result)
    return out, summary


def _beside(out, suffix):
    """``out`` with ``suffix`` appended to its name (``tuning/mth_dth.params.json``)."""
    return out.with_name(out.name + suffix)


def _plot_tuning(path, result):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(result["params"])
    fig, ax = plt.subplots(1, 2 + len(names), figsize=(3.6 * (2 + len(names)), 3.2))
    ax[0].plot(result["loss"])
    ax[0].set(xlabel="step", ylabel="objective", title="objective per start")
    ax[1].plot(result["violation"])
    ax[1].axhline(0.0, color="k", lw=0.8)
    ax[1].set(xlabel="step", title="worst violation (feasible <= 0)")
    for a, n in zip(ax[2:], names):
        a.plot(result["params"][n])
        a.set(xlabel="step", title=n)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def evaluation_table(summary):
    """The ``evaluation`` of :func:`run_tune`'s summary as a text table."""
    return evaluation.table(summary["evaluation"])
