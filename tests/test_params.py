"""Parameter presets, replacement and host-side validation (messages verbatim)."""

import dataclasses
import json
import re
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcollab as jc


@pytest.mark.parametrize(
    "experiment", ["singularity", "manipulability", "distance", "angular", "operator"]
)
def test_presets_are_valid_pytrees(experiment):
    p = jc.ControllerParams.paper(experiment)
    leaves = jax.tree.leaves(p)
    assert len(leaves) == 13 and all(isinstance(x, jax.Array) for x in leaves)
    assert jc.ControllerConfig.paper(experiment).constraints


def test_paper_values():
    p = jc.ControllerParams.paper("manipulability")
    assert np.isclose(p.manipulability.m_th, 0.06) and np.isclose(p.manipulability.m_min, 0.03)
    p = jc.ControllerParams.paper("operator")
    assert np.isclose(p.manipulability.m_th, 0.04) and np.isclose(p.deactivation.T_deact, 2.0)
    assert jc.ControllerConfig.paper("operator").names == jc.CONSTRAINTS


def test_replace_and_flat():
    p = jc.ControllerParams.paper().replace(m_th=0.05, eps=0.2)
    assert np.isclose(p.manipulability.m_th, 0.05) and np.isclose(p.dls.eps, 0.2)
    assert set(p.flat()) == {
        "B",
        "eps",
        "lambda_max",
        "m_min",
        "m_th",
        "alpha",
        "d_min",
        "d_th",
        "radius",
        "axis_tol",
        "dtheta_th",
        "dtheta_max",
        "T_deact",
    }
    with pytest.raises(jc.InvalidParams, match=re.escape("unknown parameter(s) ['m_thr']")):
        p.replace(m_thr=1.0)


@pytest.mark.parametrize(
    "overrides,message",
    [
        (dict(m_min=0.05, m_th=0.04), "m_min (0.05) must be < m_th (0.04) (Eq. 15: x- < x+)"),
        (
            dict(d_min=0.0),
            "d_min must be > 0 so that |dp_i| = 0 means 'unconstrained' (Alg. 1), got 0.0",
        ),
        (dict(d_min=0.06), "d_min (0.06) must be < d_th (0.05) (Eq. 16: x- < x+)"),
        (dict(eps=-0.1), "eps must be > 0 (Eq. 9), got -0.1"),
        (dict(lambda_max=0.0), "lambda_max must be > 0 (Eq. 9), got 0.0"),
        (
            dict(B=(1.0, 1.0, 1.0, 0.0, 1.0, 1.0)),
            "damping B must be > 0 in every direction (Eq. 1), got [1. 1. 1. 0. 1. 1.]",
        ),
        (dict(alpha=1.5), "alpha must be in [0, 1] (Eq. 14), got 1.5"),
        (dict(dtheta_th=1.0), "dtheta_th (1.0) must be < dtheta_max (1.0) (Eq. 17: x- < x+)"),
        (dict(T_deact=0.0), "T_deact must be > 0 (Eq. 21), got 0.0"),
        (dict(B=(1.0, 2.0)), "B has shape (2,); expected (6,)"),
        (dict(eps=float("nan")), "eps must be finite, got nan"),
    ],
)
def test_validation_messages(overrides, message):
    with pytest.raises(jc.InvalidParams, match=re.escape(message)):
        jc.ControllerParams.paper("operator", **overrides)


def test_a_float64_request_without_jax_float64_is_refused_not_truncated():
    """Without JAX's float64, ``dtype=float64`` would give float32 leaves (JAX truncates
    with a warning only); the parameters refuse it instead. With it, float64 leaves;
    ``None`` and Python's ``float`` are JAX's default float either way."""
    if jax.config.jax_enable_x64:
        p = jc.ControllerParams.paper("operator", dtype=jnp.float64)
        assert all(v.dtype == jnp.float64 for v in p.flat().values())
    else:
        with pytest.raises(jc.InvalidParams, match="dtype float64 needs JAX's float64"):
            jc.ControllerParams.paper("operator", dtype=jnp.float64)
        with pytest.raises(jc.errors.InvalidSafetyParams, match="needs JAX's float64"):
            jc.safety.SafetyParams.create(np.float64)
    for default in (None, float):  # JAX's default float, whichever it is
        p = jc.ControllerParams.paper("operator", dtype=default)
        assert all(v.dtype == jnp.result_type(float) for v in p.flat().values())
    p = jc.ControllerParams.paper("operator", dtype=jnp.float32)
    assert all(v.dtype == jnp.float32 for v in p.flat().values())


def test_unknown_names():
    with pytest.raises(jc.InvalidParams, match=re.escape("unknown experiment 'fig9'")):
        jc.ControllerParams.paper("fig9")
    with pytest.raises(jc.InvalidConfig, match=re.escape("constraints must be distinct names")):
        jc.ControllerConfig(constraints=("singularity", "joint_limits"))
    with pytest.raises(
        jc.InvalidConfig, match=re.escape("merge must be one of 'product', 'min', got 'max'")
    ):
        jc.ControllerConfig(merge="max")
    config = jc.ControllerConfig(merge="min", singular_values="svd")
    assert config.merge is jc.options.Merge.MIN and config.merge == "min"  # checked once
    assert config.singular_values is jc.options.SingularValues.SVD


def test_batched_validation_and_shapes():
    p = jc.ControllerParams.paper()
    batched = jax.vmap(lambda e: p.replace(eps=e))(jnp.linspace(0.05, 0.2, 4))
    jc.validate(batched)  # broadcast leaves: fine
    bad = jax.vmap(lambda e: p.replace(m_th=e))(jnp.asarray([0.05, 0.01]))
    with pytest.raises(jc.InvalidParams, match="must be < m_th"):
        jc.validate(bad)
    mixed = p.replace(eps=jnp.ones(3) * 0.1)
    with pytest.raises(
        jc.InvalidParams, match=re.escape("eps has shape (3,)") + "|" + "must share"
    ):
        jc.validate(mixed)
    with pytest.raises(jc.InvalidParams, match="validate\\(\\) needs concrete values"):
        jax.jit(jc.validate)(p)
    assert np.asarray(batched.dls.eps).shape == (4,)


@pytest.mark.parametrize("seed", range(4))
def test_traced_admissibility_equals_host_validation(seed):
    """One table, two readers: ``admissible`` (traced) is true exactly where
    ``validate`` (host) accepts, over random leaves around every bound."""
    rng = np.random.default_rng(seed)
    base = jc.ControllerParams.paper("operator")
    for _ in range(60):
        flat = {k: np.asarray(v) for k, v in base.flat().items()}
        for name in rng.choice(sorted(flat), size=3, replace=False):
            flat[name] = flat[name] * rng.choice([-1.0, 0.0, 0.5, 1.0, 3.0, 30.0])
        p = base.replace(**flat)
        try:
            jc.validate(p)
            accepted = True
        except jc.InvalidParams:
            accepted = False
        assert bool(jc.params.admissible(p)) == accepted, flat


def test_every_bound_names_a_leaf():
    leaves = set(jc.ControllerParams.paper().flat())
    assert set(jc.params.BOUNDS) == leaves
    assert {b.above for b in jc.params.BOUNDS.values() if b.above} <= leaves


def test_saved_params_record_their_rules_and_warn_under_others(tmp_path):
    tuned_under = jc.ControllerConfig(deactivation_start="real", axis_distance="ray")
    p = jc.ControllerParams.paper(m_th=0.07)
    path = p.save(tmp_path / "p.json", tuned_under)
    doc = json.loads(path.read_text())
    assert doc["rules"] == {
        "constraints": list(jc.CONSTRAINTS),
        "merge": "product",
        "axis_distance": "ray",
        "deactivation": True,
        "deactivation_start": "real",
        "deactivation_confirm": 0.05,
        "object_limits": False,
    }
    # RULES comes from the config's field metadata: every field marked, in field order.
    fields = dataclasses.fields(jc.ControllerConfig)
    assert jc.config.RULES == tuple(f.name for f in fields if f.metadata.get("rule"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the same rules: silent
        same = jc.ControllerParams.load(path, config=tuned_under)
    assert float(same.manipulability.m_th) == pytest.approx(0.07)
    other = jc.ControllerConfig(deactivation_start="last", axis_distance="ray")
    with pytest.warns(jc.RulesMismatch, match=r"deactivation_start: 'real' -> 'last'"):
        jc.ControllerParams.load(path, config=other)
    # A plain {name: value} file (no rules recorded) loads without a warning.
    (tmp_path / "flat.json").write_text(json.dumps({"m_th": 0.05}))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        flat = jc.ControllerParams.load(tmp_path / "flat.json", config=other)
    assert float(flat.manipulability.m_th) == pytest.approx(0.05)
    # The object bound is a rule: values tuned without it warn when run with it
    # (``jaxcollab run`` turns it on), also from a file that predates the rule.
    robot_config = jc.ControllerConfig(axis_distance="ray", object_limits=True)
    with pytest.warns(jc.RulesMismatch, match=r"object_limits: False -> True"):
        jc.ControllerParams.load(path, config=robot_config)
    old = dict(doc, rules={k: doc["rules"][k] for k in ("constraints", "axis_distance")})
    (tmp_path / "old.json").write_text(json.dumps(old))
    with pytest.warns(jc.RulesMismatch, match=r"object_limits: False -> True"):
        jc.ControllerParams.load(tmp_path / "old.json", config=robot_config)
