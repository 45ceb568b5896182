"""The AOT-compiled step (safety layer off) equals ``jc.step`` and the NumPy reference;
it refuses bad shapes. The layer itself: tests/test_safety.py."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxcollab as jc
from jaxcollab.realtime import compiled_step
from jaxcollab.reference import reference_for

from helpers import DTYPE, MODELS, X64, count_compilations, tol
from scenarios import extend_then_retract

LWR = MODELS / "mobile_lwr4.xml"
# Thresholds wide enough that every constraint and a deactivation ramp run in 400 samples.
WIDE = dict(eps=0.3, m_th=0.09, m_min=0.05, d_th=0.25, dtheta_th=0.2, dtheta_max=0.6, T_deact=0.3)


@pytest.fixture(scope="module")
def setup():
    robot = jc.load_robot(LWR)
    config = jc.ControllerConfig(ts=5e-3)
    params = jc.ControllerParams.paper("operator", dtype=DTYPE, **WIDE)
    state = jc.init(robot, params, robot.q_home, config)
    return (
        robot,
        params,
        config,
        state,
        compiled_step.CompiledStep(robot, params, state, config, DTYPE, safety=None),
    )


def test_equals_step_and_reference_in_closed_loop(setup):
    """Extend into the constraints and back (kinematic plant, a wrench and a base pose):
    every sample's commands and state equal ``jc.step``'s, and the reference's."""
    robot, params, config, state, compiled = setup
    n = 400
    twists = extend_then_retract(n, 0.6, 1.0, ts=config.ts)
    twists[:, 5] = 0.8 * np.sign(twists[:, 0])
    q_base, h = np.array([0.3, -0.2, 0.4]), np.array([2.0, -1, 0.5, 0.1, 0, -0.2])
    q = np.asarray(robot.q_home, float)
    compiled.restart(q)
    ref = reference_for(LWR, robot, params, config, q)
    deactivated = False
    for i in range(n):
        x = compiled_step.pack_inputs(robot, q, h_ext=h, xdot_ref_base=twists[i], q_base=q_base)
        qdot, xdot_base, a, ok = compiled.split(compiled(x))
        inputs = jc.ControllerInputs.create(
            jnp.asarray(q, DTYPE), h_ext=h, xdot_ref_base=twists[i], q_base=q_base, robot=robot
        )
        state, out = jc.step(robot, params, state, inputs, config)
        for name, got, want in [("qdot", qdot, out.qdot), ("xdot_base", xdot_base, out.xdot_base)]:
            np.testing.assert_allclose(got, want, **tol(f64=1e-10, f32=2e-4), err_msg=f"{name} {i}")
        np.testing.assert_allclose(a, out.a, **tol(f64=1e-10, f32=2e-4), err_msg=f"a at {i}")
        assert ok and bool(out.ok)
        got_d, want_d = compiled.state.deactivation, state.deactivation
        np.testing.assert_array_equal(got_d.n_start, want_d.n_start, err_msg=f"ramp starts at {i}")
        if X64:  # float32 is compared with the reference sample by sample below
            want = ref.step(q, h_ext=h, xdot_ref_base=twists[i], base_pose=q_base)
            for name, got in [("qdot", qdot), ("xdot_base", xdot_base), ("a", a)]:
                np.testing.assert_allclose(got, want[name], rtol=1e-7, atol=1e-8, err_msg=name)
        deactivated |= bool(np.any(np.asarray(out.diag.ramping)))
        q = q + qdot * config.ts
    assert deactivated and np.asarray(out.a).min() < 1, "the run must activate and deactivate"


def test_single_samples_equal_reference(setup):
    """Random joints, wrenches and base poses in the test dtype, against NumPy float64."""
    robot, params, config, state, compiled = setup
    rng = np.random.default_rng(3)
    lo, hi = np.asarray(robot.q_lo), np.asarray(robot.q_hi)
    for _ in range(20):
        q, h, qb = rng.uniform(lo + 0.2, hi - 0.2), rng.normal(0, 10, 6), rng.uniform(-1, 1, 3)
        compiled.restart(robot.q_home)
        qdot, xdot_base, a, ok = compiled.split(
            compiled(compiled_step.pack_inputs(robot, q, h_ext=h, q_base=qb))
        )
        want = reference_for(LWR, robot, params, config, np.asarray(robot.q_home)).step(
            q, h_ext=h, base_pose=qb
        )
        scale = 1 + np.abs(want["qdot"]).max()
        np.testing.assert_allclose(qdot, want["qdot"], **tol(f64=1e-8, f32=2e-3 * scale))
        np.testing.assert_allclose(xdot_base, want["xdot_base"], **tol(f64=1e-8, f32=2e-3))
        np.testing.assert_allclose(a, want["a"], **tol(f64=1e-8, f32=2e-3))


def test_bad_inputs_refused_without_recompiling(setup):
    robot, params, config, state, compiled = setup
    x = compiled_step.pack_inputs(robot, robot.q_home)
    compiled(x)
    with count_compilations() as n:
        for bad in (x[:-1], np.concatenate([x, [0.0]]), x.reshape(1, -1)):
            with pytest.raises(ValueError, match=r"packed inputs have shape .*; expected \(31,\)"):
                compiled(bad)
        x_nan = x.copy()
        x_nan[robot.nj] = np.nan  # a NaN wrench: zero commands, ok = 0, state kept
        before = compiled.state
        qdot, xdot_base, _, ok = compiled.split(compiled(x_nan))
        after = compiled.state
        compiled(x.astype(np.float32))  # another dtype is cast, not recompiled
    assert n["n"] == 0
    assert all(a.nbytes <= compiled_step.BUFFER_BYTES for a in compiled._state)  # runs inline
    assert not ok and not qdot.any() and not xdot_base.any()
    np.testing.assert_array_equal(after.deactivation.a_last, before.deactivation.a_last)
    assert int(after.step) == int(before.step) + 1
    with pytest.raises(ValueError, match="q0 must be 7 finite joint positions"):
        compiled.restart(np.full(7, np.nan))


@pytest.mark.skipif(X64, reason="checks the error float64 gives when x64 is off (float32 pass)")
def test_float64_needs_x64(setup):
    robot, params, config, state, _ = setup
    with pytest.raises(ValueError, match="dtype float64 needs JAX's float64"):
        compiled_step.CompiledStep(robot, params, state, config, np.float64)
