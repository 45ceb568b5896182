"""The safety layer's limits (docs/safety.md): joint limits in ``jc.step``, the object
bound, and the commands stage of the hardware path as a property: the acceleration
bound, the velocity limits, the speed caps at the TCP and at the points, the joint
limits, on every command sent. The measurement side: tests/test_sensing.py; the tick
through the compiled step, every fault and the random-fault sweep: tests/test_hardware.py."""

import jax
import jax.numpy as jnp
import numpy as np
import props
import pytest

import jaxcollab as jc
from jaxcollab import safety
from jaxcollab.sim import operators
from jaxcollab.sim.rollout import make_rollout

from helpers import DTYPE, MODELS, X64, sphere_distances, tol

LWR = MODELS / "mobile_lwr4.xml"
EPS = float(jnp.finfo(DTYPE).eps)


def test_bounds_brake_and_never_pass_the_limit():
    """A joint driven at full speed toward its limit (kinematic plant) brakes on the
    curve sqrt(2 a d), never passes the limit, and ends on it."""
    lo, hi, a, ts, v = -1.0, 1.0, 5.0, 1e-3, 2.0

    @jax.jit  # compiled, as the hardware tick runs it
    def tick(q):
        lo_b, hi_b = safety.joint_velocity_bounds(q, lo, hi, 1.0, a, ts)
        return q + jnp.clip(v, lo_b, hi_b) * ts

    q, qs = jnp.asarray(0.0, DTYPE), []
    for _ in range(3000):
        q = tick(q)
        qs.append(float(q))
    qs = np.array(qs)
    assert qs.max() <= hi * (1 + 4 * EPS)
    assert qs[-1] > hi - 1e-3  # it gets there
    # Braking: the speed is below the curve of deceleration a from the limit.
    speed = np.diff(qs) / ts
    roundoff = 4 * EPS / ts + 1e-6  # speeds from differences of positions in the test dtype
    assert np.all(speed <= np.sqrt(2 * a * np.maximum(hi - qs[:-1], 0)) + roundoff)
    # Past a limit the outward bound is 0 and the inward one is free of it.
    lo_b, hi_b = safety.joint_velocity_bounds(jnp.asarray(1.2, DTYPE), lo, hi, 1.0, a, ts)
    assert float(hi_b) == 0 and float(lo_b) < -1
    lo_b, hi_b = safety.joint_velocity_bounds(jnp.asarray(5.0, DTYPE), lo, hi, 0.0, a, ts)
    assert float(hi_b) == np.inf and float(lo_b) == -np.inf  # unlimited joint


@pytest.mark.skipif(not X64, reason="finite differences in float64")
@pytest.mark.parametrize("room", [0.3, 1e-3, 1e-7, 0.0])
def test_clamp_gradients_match_finite_differences(lwr, room):
    """Gradients of the scaled command w.r.t. q and the braking deceleration: finite at
    the limit (no NaN) and equal to central differences away from the kinks."""
    hi = np.asarray(lwr.q_hi)
    q0 = np.asarray(lwr.q_home, float).copy()
    q0[3] = hi[3] - room
    qdot = jnp.asarray(np.full(7, 1.5))

    def f(q, a):
        return jnp.sum(safety.scale_to_joint_limits(lwr, q, qdot, a, 1e-3)[0] * jnp.arange(1.0, 8))

    g_q, g_a = jax.grad(f, argnums=(0, 1))(jnp.asarray(q0), 5.0)
    assert np.all(np.isfinite(g_q)) and np.isfinite(g_a)
    if room > 0:
        h = room * 1e-4
        e = np.eye(7)[3] * h
        fd_q = (f(jnp.asarray(q0 + e), 5.0) - f(jnp.asarray(q0 - e), 5.0)) / (2 * h)
        fd_a = (f(jnp.asarray(q0), 5.0 + 1e-5) - f(jnp.asarray(q0), 5.0 - 1e-5)) / 2e-5
        np.testing.assert_allclose(g_q[3], fd_q, rtol=1e-5)
        np.testing.assert_allclose(g_a, fd_a, rtol=1e-5, atol=1e-9)


def test_step_keeps_joints_inside_limits(lwr):
    """The issue's case: twisting the tool about an axis the base cannot take (roll)
    for 8 s drove joint 6 far past its limit; now every joint stays inside."""
    config = jc.ControllerConfig.paper("operator")
    rollout = make_rollout(lwr, config)
    n = 8000
    sc = operators.scenario(n, xdot_ref_tool=np.tile([0, 0, 0, 0.8, 0.3, 0], (n, 1)))
    params = jc.ControllerParams.paper("operator", dtype=DTYPE)
    traj = rollout(params, sc, jnp.asarray(lwr.q_home, DTYPE), jnp.zeros(3, DTYPE))
    q = np.asarray(traj.q)
    lo, hi = np.asarray(lwr.q_lo), np.asarray(lwr.q_hi)
    slack = 4 * EPS * np.abs(hi)
    assert np.all(q <= hi + slack) and np.all(q >= lo - slack)
    assert np.any(q >= hi - 0.05) or np.any(q <= lo + 0.05), "the run must reach a limit"
    off = jc.ControllerConfig.paper("operator", joint_limits=False)
    q_off = np.asarray(make_rollout(lwr, off)(params, sc, traj.q[0], jnp.zeros(3, DTYPE)).q)
    assert np.any(q_off > hi + 0.1) or np.any(q_off < lo - 0.1), "without the clip it passes"


def test_params_validation():
    with pytest.raises(safety.InvalidSafetyParams, match=r"v_tcp_max must be > 0, got -0.1"):
        safety.SafetyParams.create(v_tcp_max=-0.1)
    with pytest.raises(safety.InvalidSafetyParams, match=r"unknown safety parameters \['vmax'\]"):
        safety.SafetyParams.create(vmax=1.0)
    with pytest.raises(safety.InvalidSafetyParams, match="base_acc_max must have shape"):
        safety.SafetyParams.create(base_acc_max=1.0)
    p = safety.SafetyParams.create(qddot_max=5.0)
    with pytest.raises(safety.InvalidSafetyParams, match="must be > ControllerConfig.joint_limit"):
        safety.validate(p, None, 5.0)
    with pytest.raises(safety.InvalidSafetyParams, match=r"tool_points must have shape \(k, 3\)"):
        safety.SafetyParams.create(tool_points=(0.0, 0.0, 0.1))
    with pytest.raises(safety.InvalidSafetyParams, match="manual_reset must be 0 or 1"):
        safety.SafetyParams.create(manual_reset=0.5)
    with pytest.raises(jc.config.InvalidConfig, match="joint_limit_decel must be > 0"):
        jc.ControllerConfig(joint_limit_decel=0.0)


@pytest.mark.parametrize("caps", ["default", "fast"])
def test_what_is_sent_stays_within_every_bound(lwr, caps):
    """The commands stage as a property: random requests (jumps up to 1.5x the velocity
    limits), joints started near their limits and driven toward them, the hold on and
    off at random, on a kinematic plant. Every command sent changes by at most the
    acceleration bound, stays within the velocity limits and the speed caps (at the
    joints it is sent at), and no joint passes its limit. ``fast``: caps so high that
    the joints reach full speed and brake on their bounds (the joint bound's case)."""
    over = {} if caps == "default" else dict(v_tcp_max=10.0, w_tcp_max=10.0, v_point_max=10.0)
    sp = safety.SafetyParams.create(DTYPE, lwr, **over)
    got = props.commands_property(lwr, sp)
    bad = {k: got[k] for k in ("acceleration", "velocity", "speed", "position")}
    assert not any(bad.values()), got
    assert got["at_acceleration"] > 1000, "the rate limiter must be at work"
    if caps == "default":
        assert got["at_speed"] > 1000, got
    else:
        assert got["near_limit"] > 100, got


def test_point_jacobians_equal_mujoco(lwr):
    """The capped points' Jacobians (the TCP, a tool point, every joint's anchor) equal
    MuJoCo's mj_jac at those points; the base's part is v + w x p."""
    import mujoco

    m = mujoco.MjModel.from_xml_path(str(LWR))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(2)
    sp = safety.SafetyParams.create(DTYPE, lwr)
    arm = [
        m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in lwr.joint_names
    ]
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tcp")
    bodies = [
        m.jnt_bodyid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in lwr.joint_names
    ]
    base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "base")
    for _ in range(5):
        q = rng.uniform(np.asarray(lwr.q_lo) + 0.1, np.asarray(lwr.q_hi) - 0.1)
        for n, qi in zip(lwr.joint_names, q):
            d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)]] = qi
        mujoco.mj_forward(m, d)
        pts = safety.point_jacobians(lwr, sp, jnp.asarray(q, DTYPE))
        R_wb = d.xmat[base].reshape(3, 3)
        R_wt = d.site_xmat[site].reshape(3, 3)
        tool = d.site_xpos[site] + R_wt @ np.asarray(sp.tool_points[0])
        points = [d.site_xpos[site], tool] + [d.xpos[b] for b in bodies]
        for i, x in enumerate(points):
            jac = np.zeros((3, m.nv))
            mujoco.mj_jac(m, d, jac, None, x, bodies[-1] if i < 2 else bodies[i - 2])
            want = R_wb.T @ jac[:, arm]
            np.testing.assert_allclose(pts.A[i, :, :7], want, atol=tol(f64=1e-9, f32=2e-5)["atol"])
        np.testing.assert_allclose(pts.Aw[:, :7], R_wb.T @ _jacr(m, d, site)[:, arm], atol=2e-5)
    p_b = np.asarray(sp.base_points)
    assert p_b.shape == (8, 3) and np.allclose(np.abs(p_b), [0.5, 0.5, 1.0])
    c = np.r_[np.zeros(7), 0.1, -0.2, 0.3]  # the base alone: v + w x p at each corner
    v = np.asarray(safety.point_speeds(pts, jnp.asarray(c, DTYPE))[0])[-8:]
    want = np.linalg.norm(np.c_[0.1 - 0.3 * p_b[:, 1], -0.2 + 0.3 * p_b[:, 0]], axis=1)
    np.testing.assert_allclose(v, want, rtol=1e-6)


def _jacr(m, d, site):
    import mujoco

    jacr = np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, None, jacr, site)
    return jacr


TOL = 1e-9 if X64 else 1e-5  # [m/s], [m]: round-off and the one-sample linearization


def test_object_bound_keeps_the_approach_speed_under_its_braking_curve():
    rng = np.random.default_rng(0)
    d_min, decel, ts = 0.001, 2.0, 1e-3
    for _ in range(50):
        J = jnp.asarray(rng.normal(size=(6, 7)), DTYPE)
        qdot = jnp.asarray(rng.normal(size=7), DTYPE)
        normal = rng.normal(size=(3, 3))
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        distance = rng.uniform(-0.01, 0.05, size=3)
        c = jc.geometry.Contact(
            p_obj=jnp.zeros((3, 3), DTYPE),
            p_sphere=jnp.zeros((3, 3), DTYPE),
            distance=jnp.asarray(distance, DTYPE),
            normal=jnp.asarray(normal, DTYPE),
        )
        out, scale = safety.scale_to_objects(J, qdot, c, d_min, decel, ts)
        approach = normal @ np.asarray(J[:3] @ out)
        allowed = np.asarray(safety.approach_bound(jnp.asarray(distance - d_min), decel, ts))
        assert np.all(approach <= allowed + TOL), (approach, allowed)
        assert 0 <= float(scale) <= 1
        np.testing.assert_allclose(out, float(scale) * np.asarray(qdot), **tol(f32=1e-6))


def test_object_bound_stops_the_sphere_at_d_min_where_the_constraint_is_off(lwr):
    """Push the TCP toward the base body with the distance constraint off: the arm
    runs the sphere into the body, unless the object bound (the robot's) is on."""
    params = jc.ControllerParams.paper("distance", dtype=DTYPE)
    q0 = jnp.asarray(lwr.q_home, DTYPE)
    n = 12000
    scenario = operators.twist_profile(n, 1e-3, axis=0, speed=-0.1, t_reverse=100.0)
    d_min, radius = float(params.distance.d_min), params.distance.radius
    closest = {}
    for on in (False, True):
        config = jc.ControllerConfig(constraints=("singularity",), object_limits=on)
        rollout = make_rollout(
            lwr, config, record=lambda s: sphere_distances(lwr, radius, s.q, s.q_base).min()
        )
        closest[on] = float(np.min(rollout(params, scenario, q0, jnp.zeros(3, DTYPE))))
    assert closest[False] < d_min - 0.01, "without the bound the sphere enters the body"
    assert closest[True] >= d_min - TOL, closest
