"""The constraint interface: the built-ins own their parameters, only the config's
constraints are measured, and docs/constraints.md's worked example, run as written:
added with one line, simulated and tuned."""

import dataclasses
import importlib.util
import re
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import jaxcollab as jc
from jaxcollab import bounds, constraints, geometry
from jaxcollab.sim import operators
from jaxcollab.studies import tuning

from helpers import DTYPE, X64

DOC = Path(__file__).resolve().parent.parent / "docs" / "constraints.md"
N = 240  # samples of 5 ms: the TCP crosses r_th = 0.95 m at about 0.8 s


@pytest.fixture(scope="module")
def reach(tmp_path_factory):
    """docs/constraints.md's example block, written as an importable module."""
    block = re.search(r"<!-- example:reach -->\s*```python\n(.*?)```", DOC.read_text(), re.S)
    path = tmp_path_factory.mktemp("example") / "reach.py"
    path.write_text(block.group(1))
    spec = importlib.util.spec_from_file_location("reach", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["reach"] = module
    spec.loader.exec_module(module)
    yield module
    del sys.modules["reach"]


def _step_shapes(robot, config, params):
    """The outputs of one step, as shapes: traced, not compiled (cheap)."""
    state = jc.init(robot, params, robot.q_home, config)
    inputs = jc.ControllerInputs.create(jnp.asarray(robot.q_home, DTYPE))
    return jax.eval_shape(jc.step, robot, params, state, inputs, config)[1]


def test_the_builtins_own_their_parameters_and_diagnostics(lwr):
    """Each built-in's leaves, defaults and bounds are the parameters' (one table), a
    default instance is one static value, and what it declares it shows."""
    params = jc.ControllerParams.paper(dtype=DTYPE)
    flat = params.flat()
    out = _step_shapes(lwr, jc.ControllerConfig(), params)
    assert jc.CONSTRAINTS == tuple(params.constraints) and set(out.diag.measures) == set(
        jc.CONSTRAINTS
    )
    for c in constraints.BUILTINS:
        assert c == type(c)() and hash(c) == hash(type(c)())  # a jit cache key
        leaves = bounds.fields(c.Params)
        assert set(leaves) == set(bounds.fields(params.constraints[c.name]))
        for name, meta in leaves.items():
            assert jc.params.BOUNDS[name] == meta["bound"]
            if name not in jc.presets.get("operator").params:  # the operator runs defaults
                np.testing.assert_allclose(flat[name], meta["default"], rtol=1e-6)
        diag = out.diag.measures[c.name]
        stacked = jax.tree.map(lambda x: np.zeros((1, *x.shape), x.dtype), diag)
        series = c.series(stacked)
        assert set(series) == set(c.labels) and all(np.shape(v) == (1,) for v in series.values())
        assert set(c.thresholds) <= set(flat), c.thresholds


def test_unknown_or_repeated_constraints_are_refused():
    with pytest.raises(jc.InvalidConfig, match="distinct names of built-ins .*angular"):
        jc.ControllerConfig(constraints=("reach",))
    with pytest.raises(jc.InvalidConfig, match="distinct names"):
        jc.ControllerConfig(constraints=("distance", constraints.Distance()))


def test_a_constraints_leaves_may_not_shadow_another_groups():
    from jaxcollab.bounds import group, leaf

    @dataclasses.dataclass(frozen=True)
    class Sphere(constraints.Constraint):
        name = "sphere"

        @group
        class Params:
            radius: jax.Array = leaf(0.1)

    with pytest.raises(jc.InvalidConfig, match="'radius' of 'sphere' is already one of 'distance'"):
        jc.ControllerParams.paper(constraints=(*constraints.BUILTINS, Sphere()))
    taken = dataclasses.make_dataclass("Dls", [], bases=(Sphere,), frozen=True)
    taken.name = "dls"
    with pytest.raises(jc.InvalidConfig, match="'dls' is taken by a core parameter group"):
        jc.ControllerParams.paper(constraints=(taken(),))


def test_only_the_configs_constraints_are_measured(lwr, monkeypatch):
    """A config of the singularity alone: its diagnostics only, no distance computed
    (geometry.closest_points never traced: nothing XLA could even remove), and a clear
    error where a consumer reads the distance; with the distance constraint the same
    count is positive."""
    calls = []
    closest = geometry.closest_points
    monkeypatch.setattr(geometry, "closest_points", lambda *a: calls.append(1) or closest(*a))
    params = jc.ControllerParams.paper(dtype=DTYPE)
    # An unusual joint_limit_decel: a config no other test traced (no cached trace).
    alone = jc.ControllerConfig(constraints=("singularity",), joint_limit_decel=4.321)
    out = _step_shapes(lwr, alone, params)
    assert set(out.diag.measures) == {"singularity"} and calls == []
    with pytest.raises(jc.InvalidConfig, match="'distance' constraint.*'singularity',"):
        out.diag.measure("distance", "distance")
    both = jc.ControllerConfig(constraints=("singularity", "distance"), joint_limit_decel=4.321)
    out = _step_shapes(lwr, both, params)
    assert set(out.diag.measures) == {"singularity", "distance"} and len(calls) > 0


def test_a_config_needs_its_constraints_parameters(lwr, reach):
    config = jc.ControllerConfig(constraints=(*constraints.BUILTINS, reach.Reach()))
    with pytest.raises(jc.InvalidConfig, match=r"need parameters for \['reach'\]"):
        jc.init(lwr, jc.ControllerParams.paper(dtype=DTYPE), lwr.q_home, config)


def test_the_worked_example_runs_and_tunes(lwr, reach, tmp_path):
    builtins = constraints.BUILTINS
    config = jc.ControllerConfig(constraints=(*builtins, reach.Reach()), ts=5e-3)  # the line
    params = jc.ControllerParams.paper(dtype=DTYPE, constraints=config.constraints)
    assert (
        float(params.reach.r_th) == pytest.approx(0.95) and params.bounds()["r_max"].above == "r_th"
    )
    with pytest.raises(jc.InvalidParams, match=re.escape("r_th (1.2) must be < r_max")):
        jc.ControllerParams.paper(constraints=config.constraints, r_th=1.2)
    scenario = operators.twist_profile(N, config.ts, speed=0.15, t_start=0.0, t_reverse=9.0)
    q0, qb0 = jnp.asarray(lwr.q_home, DTYPE), jnp.zeros(3, DTYPE)
    rollout = jc.sim.make_rollout(lwr, config, jit=False)  # the kinematic plant
    # Tune r_th (r_max frozen: the reparametrization keeps r_th < r_max, read off the
    # bounds) so that the base moves less: the loss is its mean squared vx [m^2/s^2].
    reparam = tuning.Reparam.create(("r_th",), params)

    def loss(u):
        out = rollout(reparam.to_params(u), scenario, q0, qb0).out
        value = jnp.mean(out.xdot_base[:, 0] ** 2)
        return value, (value, out)

    # One compiled function simulates and differentiates: for one leaf, forward mode
    # gives jax.grad's gradient and compiles in about half its time (16-26 s against
    # 31-39 s for this rollout, at a load of 4 on 2 cores).
    grad_value_out = jax.jit(jax.jacfwd(loss, has_aux=True))
    u = reparam.from_params(params)
    grad, (value, out) = grad_value_out(u)

    r = np.asarray(out.diag.measures["reach"]["r"])  # its diagnostics appear
    a_reach = np.asarray(out.diag.a_each[:, 4])  # its row: the config's fifth
    assert r[0] < 0.95 < r.max() < 1.10, "the run crosses r_th, short of r_max"
    assert np.all(a_reach[r < 0.95] == 1) and a_reach[:, 0].min() < 0.8
    np.testing.assert_array_equal(a_reach[:, 2:], 1)
    a, a_builtins = np.asarray(out.a), np.prod(np.asarray(out.diag.a_each[:, :4]), axis=1)
    np.testing.assert_allclose(a, a_builtins * a_reach, rtol=1e-6)  # Eq. (22)'s product
    assert np.max(a_builtins[:, 0] - a[:, 0]) > 0.2, "it changes a"

    g = float(grad["r_th"])
    assert np.isfinite(g) and g < 0, "a later take-over moves the base less"
    if X64:  # a central difference needs float64
        h = 1e-5
        plus, minus = (float(grad_value_out({"r_th": u["r_th"] + d})[1][0]) for d in (h, -h))
        np.testing.assert_allclose(g, (plus - minus) / (2 * h), rtol=1e-5)
    opt = optax.adam(0.1)
    state, losses = opt.init(u), [float(value)]
    for _ in range(3):
        updates, state = opt.update(grad, state)
        u = optax.apply_updates(u, updates)
        grad, (value, _) = grad_value_out(u)
        losses.append(float(value))
    assert all(b < a for a, b in zip(losses, losses[1:])), losses
    tuned = reparam.to_params(u)
    jc.validate(tuned)
    assert 0.95 < float(tuned.reach.r_th) < float(tuned.reach.r_max) == pytest.approx(1.10)
    path = tuned.save(tmp_path / "reach.params.json", config)  # and back, by its names
    loaded = jc.ControllerParams.load(path, dtype=DTYPE, config=config)
    assert float(loaded.reach.r_th) == pytest.approx(float(tuned.reach.r_th), rel=1e-6)
