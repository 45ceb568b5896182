"""Gradient tuning: the reparametrization keeps the paper's orderings, the rollout
gradient equals central finite differences (float64) and is finite (float32), optax
lowers the loss, and the TOML studies run end to end through the CLI."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcollab as jc
from jaxcollab import cli
from jaxcollab.studies import study_file, tuning

from helpers import DTYPE, X64

WEIGHTS = dict(base_travel_local=20.0, tracking_rms=10.0, base_jerk_rms=2e-4)


@pytest.fixture(scope="module")
def problem():
    # 0.6 s: local work, then a fast reach (seed 1: one out, one toward the base);
    # thresholds high enough that manipulability and distance act (both gradients > 0).
    return tuning.reach_problem(
        WEIGHTS,
        scenarios=2,
        duration=0.6,
        seed=1,
        dtype=DTYPE,
        params=dict(m_th=0.09, d_th=0.2),
        generator=dict(p_local_only=0.0),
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


def test_rollout_gradient_matches_finite_differences(problem):
    if not X64:
        pytest.skip("finite differences need float64 (the float32 check is the next test)")
    # d_th = 0.25: at 0.2 the distance constraint barely acts in these 0.6 s once
    # Eq. (21) is confirmed over 50 ms (|dL/dd_th| 5e-4, a switch instant within +-h).
    x0 = jnp.asarray([0.09, 0.25])
    f = jax.jit(lambda x: problem.loss(problem.params.replace(m_th=x[0], d_th=x[1]))[0])
    g = jax.jit(jax.grad(lambda x: problem.loss(problem.params.replace(m_th=x[0], d_th=x[1]))[0]))(
        x0
    )
    h = 1e-6
    fd = np.array([(f(x0.at[i].add(h)) - f(x0.at[i].add(-h))) / (2 * h) for i in range(2)])
    assert np.all(np.abs(fd) > 1e-3), fd  # both thresholds act in these rollouts
    np.testing.assert_allclose(g, fd, rtol=1e-4)


def test_checkpointed_gradient_is_the_same_and_finite(problem):
    """jax.checkpoint changes memory, not values; float32 gradients are finite."""
    x0 = jnp.asarray([0.09, 0.2], DTYPE)
    loss = lambda prob: lambda x: prob.loss(prob.params.replace(m_th=x[0], d_th=x[1]))[0]
    g = jax.jit(jax.grad(loss(problem)))(x0)
    g_ckpt = jax.jit(jax.grad(loss(problem.replace(checkpoint=64))))(x0)
    assert np.all(np.isfinite(g)) and np.all(np.abs(g) > 0), g
    np.testing.assert_allclose(g_ckpt, g, rtol=1e-9 if X64 else 1e-4)


def test_tune_lowers_the_loss_and_keeps_orderings(problem):
    res = tuning.tune(
        problem,
        ("m_th", "d_th"),
        {"m_th": [0.09, 0.07], "d_th": [0.2, 0.25]},
        steps=4,
        learning_rate=0.2,
        progress=None,
    )
    assert res["loss"].shape == (4, 2) and res["rollouts"] == 4 * 2 * 2
    assert res["best_loss"] < res["loss"][0].min()
    assert np.all(res["params"]["m_th"] > float(problem.params.manipulability.m_min))
    assert np.all(res["params"]["d_th"] > float(problem.params.distance.d_min))
    with pytest.raises(jc.InvalidParams, match="starts must give exactly"):
        tuning.tune(problem, ("m_th", "d_th"), {"m_th": [0.05]}, steps=1, progress=None)


def test_inadmissible_params_give_a_nan_loss_not_a_small_one(problem):
    bad = problem.params.replace(d_th=0.0005)  # below d_min: the controller commands zero
    assert np.isnan(float(problem.loss(bad)[0]))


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


CONFIG = """
[problem]
scenarios = 2
duration = 0.3
dtype = "{dtype}"
[problem.params]
m_th = 0.09
d_th = 0.2
[loss]
base_travel_local = 20.0
tracking_rms = 10.0
base_jerk_rms = 2e-4
[sweep]
chunk = 4
[sweep.grid]
m_th = {{ start = 0.05, stop = 0.1, num = 3 }}
d_th = [0.15, 0.3]
[tune]
params = ["m_th", "d_th"]
steps = 2
held_out = 2
operator = false
[tune.starts]
m_th = [0.09]
d_th = [0.2]
"""


def test_cli_sweep_and_tune(tmp_path, capsys):
    path = tmp_path / "study.toml"
    path.write_text(CONFIG.format(dtype=jnp.dtype(DTYPE).name))
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "sw")]) == 0
    points, results, meta = jc_sweep_load(tmp_path / "sw")
    assert results["loss"].shape == (6,) and meta["rollouts"] == 12
    assert (tmp_path / "sw_loss.png").exists() and (tmp_path / "sw_t_activation.png").exists()
    assert cli.main(["tune", str(path), "--out", str(tmp_path / "tu")]) == 0
    tuned = jc.ControllerParams.load(tmp_path / "tu" / "params.json")
    doc = json.loads((tmp_path / "tu" / "params.json").read_text())
    assert doc["rules"] == {  # the rules it was tuned under (the robot's, but the ray)
        "deactivation_start": "real",
        "axis_distance": "ray",
        "constraints": ["singularity", "manipulability", "distance", "angular"],
    }
    summary = json.loads((tmp_path / "tu" / "summary.json").read_text())
    ev = summary["evaluation"]
    assert set(ev) == {"training", "held_out"} and summary["scenarios"]["held_out"] == 2
    # The tuner's loss and the evaluation's come from two programs (the tuning step, a
    # plain evaluation): float32 round-off, carried through the closed loop, shows
    # (seen: 1.4e-3 relative).
    assert summary["best_loss"] == pytest.approx(
        ev["training"]["study"]["tuned"]["loss"], rel=1e-5 if X64 else 5e-3
    )
    tuned_train = ev["training"]["study"]["tuned"]
    assert sum(tuned_train["terms"].values()) == pytest.approx(tuned_train["loss"], rel=1e-5)
    assert ev["held_out"]["paper_rules"]["paper"]["loss"] > 0
    assert float(tuned.manipulability.m_th) == pytest.approx(
        summary["best_params"]["m_th"], rel=1e-6
    )
    assert "tune: best loss" in capsys.readouterr().out


def jc_sweep_load(path):
    from jaxcollab.studies import sweep

    return sweep.load(path)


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


def test_inadmissible_sweep_points_are_refused_on_the_host(problem):
    from jaxcollab.studies import sweep

    points = sweep.grid(m_th=[0.01, 0.05], d_th=[0.2])  # 0.01 < m_min
    with pytest.raises(jc.InvalidParams, match="m_min .* must be < m_th"):
        study_file.check_points(problem, points)
    study_file.check_points(problem, sweep.grid(m_th=[0.03, 0.05], d_th=[0.2]))
