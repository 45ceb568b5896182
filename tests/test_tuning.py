"""Gradient tuning: the reparametrization keeps the paper's orderings, the rollout
gradient of the objective and of the augmented Lagrangian equals central finite
differences (float64), float32 autodiff agrees with float64's, the tuner reaches the
feasible set and lowers the objective, held-out seeds differ from training ones, the
paper's rules are applied, and the TOML studies run end to end through the CLI."""

import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcollab as jc
from jaxcollab.studies import study_file, tuning

from helpers import CLI_STUDY, DTYPE, X64

TUNING = Path(__file__).resolve().parent.parent / "tuning"
WEIGHTS = dict(tracking_transport=20.0, base_jerk_transport=0.5)
CONSTRAINTS = dict(
    base_travel_local={"max": 0.001},
    manipulability_min={"min": 0.02},
    distance_min={"min": 0.001},
)


def small_problem(dtype=DTYPE, **kw):
    # 0.6 s: local work, then a fast reach (seed 1: one out, one toward the base);
    # thresholds above the home pose's m (0.085) and distance (0.217 m), so both
    # constraints act from the start (both gradients > 0) and the base moves during
    # the local work (the travel constraint is violated).
    return tuning.reach_problem(
        WEIGHTS,
        scenarios=2,
        duration=0.6,
        seed=1,
        dtype=dtype,
        params=dict(m_th=0.09, d_th=0.25),
        generator=dict(p_local_only=0.0),
        constraints=CONSTRAINTS,
        **kw,
    )


def test_reparam_round_trip_and_orderings():
    p = jc.ControllerParams.paper(dtype=DTYPE)
    names = ("m_min", "m_th", "d_th", "alpha", "dtheta_th", "dtheta_max", "B")
    r = tuning.Reparam.create(names, p)
    back = r.to_params(r.from_params(p))
    for k, v in p.flat().items():
        np.testing.assert_allclose(back.flat()[k], v, rtol=1e-5)
    for seed in range(20):  # any u gives admissible parameters
        keys = jax.random.split(jax.random.key(seed), len(names))
        u = {
            n: 4 * jax.random.normal(k, jnp.shape(p.flat()[n]), DTYPE) for n, k in zip(names, keys)
        }
        assert bool(jc.params.admissible(r.to_params(u))), u
    with pytest.raises(jc.InvalidParams, match="tune some of"):
        tuning.Reparam.create(("m_thr",), p)


@pytest.mark.parametrize("name", ["m_min", "d_min", "dtheta_th"])
def test_a_lower_leaf_tuned_alone_stays_below_its_frozen_upper(name):
    p = jc.ControllerParams.paper(dtype=DTYPE)
    r = tuning.Reparam.create((name,), p)
    np.testing.assert_allclose(
        r.to_params(r.from_params(p)).flat()[name], p.flat()[name], rtol=1e-5
    )
    for u in (-8.0, 0.0, 3.0, 8.0):
        assert bool(jc.params.admissible(r.to_params({name: jnp.asarray(u, DTYPE)}))), (name, u)


def test_a_leaf_on_its_lower_bound_cannot_be_tuned():
    p = jc.ControllerParams.paper(dtype=DTYPE, dtheta_th=0.0)
    with pytest.raises(jc.InvalidParams, match="cannot tune dtheta_th .* sits on its lower bound"):
        tuning.Reparam.create(("dtheta_th", "dtheta_max"), p)


@pytest.fixture(scope="module")
def problem():
    return small_problem()


def merit_fn(prob):
    """The augmented Lagrangian as a function of ``x = (m_th, d_th)`` and the multipliers."""
    return lambda x, lam: prob.merit(prob.params.replace(m_th=x[0], d_th=x[1]), lam, tuning.RHO)[0]


@pytest.fixture(scope="module")
def compiled(problem):
    """The problem's jitted loss, merit and merit gradient (compiled once, shared)."""
    f = merit_fn(problem)
    return dict(loss=jax.jit(problem.loss), merit=jax.jit(f), grad=jax.jit(jax.grad(f)))


def multipliers(prob, value, dtype=DTYPE):
    return jnp.full((prob.n_scenarios, prob.n_constraints), value, dtype)


X0 = (0.09, 0.25)


@pytest.mark.skipif(
    not X64,
    reason="finite differences need float64 (the float32 gradient is checked against float64's below)",
)
def test_rollout_gradient_matches_finite_differences(problem, compiled):
    """The objective with the constraints' penalty, without and with multipliers."""
    x0 = jnp.asarray(X0)
    for value in (0.0, 0.5):
        lam = multipliers(problem, value)
        g = compiled["grad"](x0, lam)
        h = 1e-6
        f = lambda x: compiled["merit"](x, lam)
        fd = np.array([(f(x0.at[i].add(h)) - f(x0.at[i].add(-h))) / (2 * h) for i in range(2)])
        assert np.all(np.abs(fd) > 1e-3), fd  # both thresholds act in these rollouts
        np.testing.assert_allclose(g, fd, rtol=1e-4, err_msg=f"multipliers {value}")


@pytest.mark.skipif(not X64, reason="float64 is the reference; the float64 pass runs both")
def test_float32_gradient_agrees_with_float64(problem, compiled):
    """What a GPU tunes in: float32 autodiff through the closed loop within 1e-2
    (relative, each component) of float64's, on the study's objective and penalty."""
    p32 = small_problem(jnp.float32)
    g32 = jax.jit(jax.grad(merit_fn(p32)))(
        jnp.asarray(X0, jnp.float32), multipliers(p32, 0.5, jnp.float32)
    )
    g64 = compiled["grad"](jnp.asarray(X0), multipliers(problem, 0.5))
    assert g32.dtype == jnp.float32 and g64.dtype == jnp.float64
    np.testing.assert_allclose(np.asarray(g32, float), g64, rtol=1e-2)


@pytest.mark.once
def test_checkpointed_gradient_is_the_same_and_finite(problem, compiled):
    """jax.checkpoint changes memory, not values (float64 pass only: its two gradient
    programs took 266 s of the float32 pass; float32 gradients are the float32 tuner's,
    checked by test_tune_reaches_the_feasible_set_and_keeps_orderings)."""
    x0, lam = jnp.asarray(X0, DTYPE), multipliers(problem, 0.5)
    g = compiled["grad"](x0, lam)
    g_ckpt = jax.jit(jax.grad(merit_fn(problem.replace(checkpoint=64))))(x0, lam)
    assert np.all(np.isfinite(g)) and np.all(np.abs(g) > 0), g
    np.testing.assert_allclose(g_ckpt, g, rtol=1e-9 if X64 else 1e-4)


def test_tune_reaches_the_feasible_set_and_keeps_orderings(problem):
    """Both starts move the base during local work (infeasible); the augmented
    Lagrangian brings them inside the constraints and the best point is feasible."""
    res = tuning.tune(
        problem,
        ("m_th", "d_th"),
        {"m_th": [0.09, 0.1], "d_th": [0.25, 0.3]},
        steps=6,
        learning_rate=0.2,
        progress=None,
    )
    assert res["loss"].shape == (6, 2) and res["rollouts"] == 6 * 2 * 2
    assert np.all(res["violation"][0] > 0), res["violation"]  # both starts infeasible
    assert res["best_feasible"] and res["best_violation"] <= 0, res["violation"]
    i = np.argmax(res["violation"] <= 0, axis=0)
    assert np.all(res["params"]["m_th"] > float(problem.params.manipulability.m_min))
    assert np.all(res["params"]["d_th"] > float(problem.params.distance.d_min))
    # Feasible means every scenario's base moved at most 1 mm during local work.
    best = problem.params.replace(**res["best_params"])
    m = jax.jit(problem.loss)(best)[1]
    assert float(jnp.max(m.base_travel_local)) <= 1e-3, (i, m.base_travel_local)
    with pytest.raises(jc.InvalidParams, match="starts must give exactly"):
        tuning.tune(problem, ("m_th", "d_th"), {"m_th": [0.05]}, steps=1, progress=None)


def test_inadmissible_params_give_a_nan_loss_not_a_small_one(problem, compiled):
    bad = problem.params.replace(d_th=0.0005)  # below d_min: the controller commands zero
    assert np.isnan(float(compiled["loss"](bad)[0]))


def test_held_out_scenarios_never_come_from_the_training_seed(problem, tmp_path):
    with pytest.raises(ValueError, match="held-out seed 1 is the training seed"):
        problem.resample(1, 2)
    other = problem.resample(2, 2)
    assert not np.allclose(other.scenarios.target_pos, problem.scenarios.target_pos)
    path = tmp_path / "s.toml"
    path.write_text(
        CLI_STUDY.format(dtype="float64").replace("held_out = 2", "held_out = 2\nheld_out_seed = 0")
    )
    with pytest.raises(study_file.InvalidStudy, match="held_out_seed 0 equals"):
        study_file.load(path)


def test_the_paper_rules_are_the_papers_and_change_the_result(problem, compiled):
    """Every ControllerConfig field is either a rule the paper fixes or structure;
    under the paper's rules (Algorithm 1's |dp_i|, no limits) the same values give
    another result where the rules act: here a light damping (B / 5) asks for more
    than the joints' velocity limits, which only the study's rules enforce."""
    from jaxcollab.studies import problem as problem_module

    fields = {f.name for f in dataclasses.fields(jc.ControllerConfig)}
    rules, structure = set(problem_module.PAPER_RULES), set(problem_module.STRUCTURE)
    assert fields == rules | structure and not rules & structure, fields ^ (rules | structure)
    paper = problem.paper_rules()
    for k, v in problem_module.PAPER_RULES.items():
        assert getattr(paper.config, k) == v, k
    assert paper.config != problem.config
    # B / 5: without the limits the arm runs away (joint margins of -2e6 by the end);
    # B / 20 ran away so far (-1e20) that float32 overflowed to inf, or not, with the
    # compilation: the check must not rest on that.
    light = problem.params.replace(B=problem.params.damping.B / 5)
    a = float(compiled["loss"](light)[0])
    b = float(jax.jit(paper.loss)(light)[0])
    # The loss explodes with it (seen: 4.0e2 against 1.0e12 in float64, 3.6e2 against
    # 5.9e11 in float32).
    assert np.isfinite(a) and a < 1e4, a
    assert b > 1e3 * a, f"the paper's rules gave {b}, the study's {a}: not applied"


def test_params_save_load(tmp_path):
    p = jc.ControllerParams.paper(dtype=DTYPE, m_th=0.07, B=(10, 20, 30, 1, 2, 3))
    q = jc.ControllerParams.load(p.save(tmp_path / "p.json"), dtype=DTYPE)
    jax.tree.map(lambda a, b: np.testing.assert_array_equal(a, b), p, q)
    (tmp_path / "bad.json").write_text(json.dumps({"m_th": 0.01}))  # below m_min
    with pytest.raises(jc.InvalidParams, match="m_min .* must be < m_th"):
        jc.ControllerParams.load(tmp_path / "bad.json")
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(jc.InvalidParams, match="cannot read parameters"):
        jc.ControllerParams.load(tmp_path / "broken.json")


def test_study_config_errors(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("[problem]\nscenarios = 2\n")
    with pytest.raises(study_file.InvalidStudy, match=r"missing the \[loss\] section"):
        study_file.load(path)
    path.write_text("[problem]\nscenarios = 2\nhorizon = 3\n[loss]\ntracking_rms = 1.0\n")
    with pytest.raises(
        study_file.InvalidStudy, match=r"unknown \[problem\] key\(s\) \['horizon'\]"
    ):
        study_file.load(path)
    path.write_text("[problem]\n[loss]\ntracking = 1.0\n")
    with pytest.raises(study_file.InvalidStudy, match="unknown metric"):
        study_file.load(path)
    path.write_text(
        "[problem]\n[loss]\ntracking_rms = 1.0\n[tune]\nparams = ['m_th']\nstarts = {m_th = [0.05]}\nstep = 50\n"
    )
    with pytest.raises(study_file.InvalidStudy, match=r"unknown \[tune\] key\(s\) \['step'\]"):
        study_file.load(path)
    path.write_text("[problem]\n[loss]\ntracking_rms = 1.0\n[tune]\nsteps = 5\n")
    with pytest.raises(study_file.InvalidStudy, match=r"\[tune\] needs \['params', 'starts'\]"):
        study_file.load(path)
    path.write_text(
        "[problem]\n[loss]\ntracking_rms = 1.0\n[constraints]\nbase_travel = {max = 1}\n"
    )
    path.write_text(path.read_text().replace("base_travel =", "base_travle ="))
    with pytest.raises(
        study_file.InvalidStudy, match=r"\[constraints\] unknown metric 'base_travle'"
    ):
        study_file.load(path)
    path.write_text(
        "[problem]\n[loss]\ntracking_rms = 1.0\n[constraints]\nbase_travel = {max = 1, min = 0}\n"
    )
    with pytest.raises(study_file.InvalidStudy, match="exactly one of max or min"):
        study_file.load(path)
    path.write_text("[problem]\n[loss]\ntracking_rms = 1.0\n[objective]\n")
    with pytest.raises(study_file.InvalidStudy, match=r"unknown section\(s\) \['objective'\]"):
        study_file.load(path)


def test_a_study_extends_another_ones_problem_not_its_runs(tmp_path):
    """``extends`` takes the base's [problem], [loss] and [constraints], this file's keys
    replacing theirs (``[problem.params]`` key by key), never its [sweep] or [tune]; a
    bad value, a missing base and a cycle are named."""
    (tmp_path / "base.toml").write_text(
        "[problem]\nscenarios = 3\n[problem.params]\nm_th = 0.05\nd_th = 0.1\n"
        "[loss]\ntracking_rms = 1.0\n"
        "[constraints]\nbase_travel = {max = 1}\nsigma_min = {min = 0.01}\n"
        "[sweep]\nout = 'base'\n"
        "[tune]\nparams = ['m_th']\nstarts = {m_th = [0.05]}\nout = 'base'\n"
    )
    child = tmp_path / "sub" / "child.toml"
    child.parent.mkdir()
    child.write_text(
        "extends = '../base.toml'\n[problem.params]\nd_th = 0.2\n[loss]\nbase_jerk_rms = 2.0\n"
        "[constraints]\nbase_travel = {min = 0.5}\n"
    )
    cfg = study_file.load(child)
    assert cfg["problem"] == {"scenarios": 3, "params": {"m_th": 0.05, "d_th": 0.2}}
    assert cfg["loss"] == {"tracking_rms": 1.0, "base_jerk_rms": 2.0}
    assert cfg["constraints"] == {"base_travel": {"min": 0.5}, "sigma_min": {"min": 0.01}}
    assert "sweep" not in cfg and "tune" not in cfg  # the base's runs are its own
    # The shipped six-threshold study is the two-threshold one's problem.
    shipped = {n: study_file.load(TUNING / f"{n}.toml") for n in ("mth_dth", "thresholds")}
    for section in study_file.SHARED_SECTIONS:
        assert shipped["thresholds"][section] == shipped["mth_dth"][section]
    child.write_text("extends = 3\n")
    with pytest.raises(study_file.InvalidStudy, match="extends must be a study file's name"):
        study_file.load(child)
    child.write_text("extends = 'nowhere.toml'\n[loss]\ntracking_rms = 1.0\n")
    with pytest.raises(
        study_file.InvalidStudy, match=r"child.toml: extends .*nowhere.toml: .*cannot read"
    ):
        study_file.load(child)
    (tmp_path / "base.toml").write_text("extends = 'sub/child.toml'\n")
    child.write_text("extends = '../base.toml'\n")
    with pytest.raises(study_file.InvalidStudy, match=r"cycle: .*child.toml -> .*base.toml -> "):
        study_file.load(child)


def test_inadmissible_sweep_points_are_refused_on_the_host(problem):
    from jaxcollab.studies import sweep

    points = sweep.grid(m_th=[0.01, 0.05], d_th=[0.2])  # 0.01 < m_min
    with pytest.raises(jc.InvalidParams, match="m_min .* must be < m_th"):
        study_file.check_points(problem, points)
    study_file.check_points(problem, sweep.grid(m_th=[0.03, 0.05], d_th=[0.2]))


def test_one_definition_of_local_work(problem):
    """The generator, the metrics and Sec. IV-C mark local work the same way: the
    samples before the local work ends (IV-C: the paper's 12 s)."""
    from jaxcollab.sim import scenario_generator
    from jaxcollab.studies import problem as problem_module

    op = tuning.operator_problem(problem)
    ts = problem.config.ts
    n = op.local.shape[1]
    np.testing.assert_array_equal(
        op.local[0], scenario_generator.local_work(n, ts, 12.0, op.local.dtype)
    )
    assert problem_module.OPERATOR_LOCAL_WORK_END == 12.0 and float(op.local.sum()) == 12000
    for local in np.asarray(problem.local):  # a prefix of each generated scenario
        k = int(local.sum())
        assert k > 0 and np.all(local[:k] == 1) and np.all(local[k:] == 0)


@pytest.mark.once
def test_the_generated_local_work_reaches_as_deep_as_sec_iv_c():
    """The default generator's deepest local work (the far low corners, local work only,
    the base kept still) brings the closed loop's m as low as Sec. IV-C's first 12 s do,
    and not much lower: a threshold that keeps the generated local work still keeps
    IV-C's still; both lie within 0.001 of the paper's m_th (docs/tuning.md)."""
    prob = tuning.reach_problem(
        WEIGHTS, scenarios=16, duration=10.0, params=dict(m_th=0.0205), constraints=CONSTRAINTS
    )
    f = jax.jit(prob.metrics)
    generated = f(prob.params)
    op = tuning.operator_problem(prob, duration=12.0)
    iv_c = f(prob.params, op.data)
    assert float(jnp.max(generated.base_travel_local)) == 0.0 == float(iv_c.base_travel_local[0])
    only = np.asarray(prob.local).sum(axis=1) == prob.local.shape[1]
    deepest = float(np.min(np.asarray(generated.manipulability_min)[only]))
    m_iv_c = float(iv_c.manipulability_min[0])
    m_th = float(jc.ControllerParams.paper("operator").flat()["m_th"])
    assert m_iv_c - 0.002 < deepest < m_iv_c, (deepest, m_iv_c)
    assert abs(deepest - m_th) < 0.001 and abs(m_iv_c - m_th) < 0.001, (deepest, m_iv_c, m_th)


@pytest.mark.once
def test_cma_es_baseline_runs_on_the_same_problem_and_budget(problem):
    """The gradient-free baseline: same merit and coordinates, K x S rollouts a
    generation under one vmap; it starts infeasible, its best point is feasible."""
    pytest.importorskip("evosax")
    from jaxcollab.studies import cmaes

    res = cmaes.cma_es(
        problem,
        ("m_th", "d_th"),
        {"m_th": 0.09, "d_th": 0.25},
        generations=4,
        population=4,
        progress=None,
    )
    assert res["loss"].shape == (4, 4) and res["rollouts"] == 4 * 4 * problem.n_scenarios
    assert res["best_feasible"], res["violation"]
    best = problem.params.replace(**res["best_params"])
    m = jax.jit(problem.loss)(best)[1]
    assert float(jnp.max(m.base_travel_local)) <= 1e-3
    assert np.all(res["params"]["m_th"] > float(problem.params.manipulability.m_min))


@pytest.mark.skipif(X64, reason="the refusal needs JAX's float64 off (the float32 pass)")
def test_a_float64_study_without_jax_float64_is_refused():
    """Not silently made float32 (JAX truncates with a warning): a clear error."""
    with pytest.raises(jc.errors.InvalidStudy, match="dtype float64 needs JAX's float64"):
        small_problem(jnp.float64)


def test_a_float64_study_turns_on_jax_float64(monkeypatch):
    """What the CLI calls before it makes an array, on the study's ``[problem] dtype``."""
    calls = []
    monkeypatch.setattr(jax.config, "update", lambda *a: calls.append(a))
    study_file.use_dtype({"problem": {"dtype": "float32"}})
    study_file.use_dtype({"problem": {}})
    assert calls == []
    study_file.use_dtype({"problem": {"dtype": "float64"}})
    assert calls == [("jax_enable_x64", True)]
