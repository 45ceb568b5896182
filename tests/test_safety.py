"""The safety layer (docs/safety.md): joint limits in ``jc.step``, the wrench, the TCP
speed cap, acceleration limits across every fault, and random operators in batch."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcollab as jc
from jaxcollab import kinematics, safety
from jaxcollab.realtime import compiled_step
from jaxcollab.sim import operators, plants
from jaxcollab.sim.rollout import make_rollout

from helpers import DTYPE, MODELS, X64, tol

LWR = MODELS / "mobile_lwr4.xml"
EPS = float(jnp.finfo(DTYPE).eps)


@pytest.fixture(scope="module")
def lwr():
    return jc.load_robot(LWR)


def test_bounds_brake_and_never_pass_the_limit():
    """A joint driven at full speed toward its limit (kinematic plant) brakes on the
    curve sqrt(2 a d), never passes the limit, and ends on it."""
    lo, hi, a, ts = -1.0, 1.0, 5.0, 1e-3
    q, v, qs = jnp.asarray(0.0, DTYPE), 2.0, []
    for _ in range(3000):
        lo_b, hi_b = safety.joint_velocity_bounds(q, lo, hi, 1.0, a, ts)
        qdot = jnp.clip(v, lo_b, hi_b)
        q = q + qdot * ts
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
    p = safety.SafetyParams.create(qddot_max=2.0)
    with pytest.raises(safety.InvalidSafetyParams, match="must be >= ControllerConfig.joint_limit"):
        safety.validate(p, None, 5.0)
    with pytest.raises(jc.config.InvalidConfig, match="joint_limit_decel must be > 0"):
        jc.ControllerConfig(joint_limit_decel=0.0)


def test_wrench_tare_filter_deadband():
    """A sensor offset is tared away, a step is low-passed at the cutoff's time
    constant, the deadband removes a small push, and a NaN leaves the state alone."""
    p = safety.SafetyParams.create(DTYPE, wrench_cutoff=10.0, tare_time=0.1, force_deadband=1.0)
    ts, bias = 1e-3, np.array([3.0, -2.0, 5.0, 0.1, 0.2, -0.1])
    s = safety.initial_state(7, DTYPE)
    cond = jax.jit(lambda s, h: safety.condition_wrench(p, s, h, ts))
    for _ in range(100):
        s, h = cond(s, jnp.asarray(bias, DTYPE))
        assert not np.any(np.asarray(h))  # zero while taring
    np.testing.assert_allclose(s.h_bias, bias, **tol(f32=1e-5))
    push = np.array([0.0, 0, 20, 0, 0, 0])
    out = []
    for _ in range(200):
        s, h = cond(s, jnp.asarray(bias + push, DTYPE))
        out.append(np.asarray(h))
    out = np.array(out)
    # first order: 20 (1 - exp(-2 pi fc t)) minus the 1 N deadband, along z only
    t = np.arange(1, 201) * ts
    alpha = 1 - np.exp(-2 * np.pi * 10 * ts)
    want = np.maximum(20 * (1 - (1 - alpha) ** np.arange(1, 201)) - 1.0, 0)
    np.testing.assert_allclose(out[:, 2], want, atol=1e-4)
    assert np.all(out[:, [0, 1, 3, 4, 5]] == 0) and t[-1] > 0
    before = s
    s, h = cond(s, jnp.full(6, jnp.nan, DTYPE))
    assert np.all(np.isnan(h))  # passed on, so the step refuses it
    for a, b in zip(s, before):
        np.testing.assert_array_equal(a, b)
    small = safety.initial_state(7, DTYPE)._replace(n_tare=jnp.asarray(1000, jnp.int32))
    for _ in range(500):
        small, h = cond(small, jnp.asarray([0.0, 0.8, 0, 0, 0, 0.05], DTYPE))
    assert not np.any(np.asarray(h))  # inside both deadbands


@pytest.fixture(scope="module")
def compiled(lwr):
    params = jc.ControllerParams.paper("operator", dtype=DTYPE)
    config = jc.ControllerConfig.paper("operator", deactivation_start="last", axis_distance="ray")
    state = jc.init(lwr, params, lwr.q_home, config)
    return compiled_step.CompiledStep(lwr, params, state, config, DTYPE)


def _drive(step, n, fault_at=(), nan_at=(), push=(0.0, 0.0, 40.0, 0.0, 0.0, 0.0), code=1):
    """Kinematic plant under a constant push; ``fault_at`` ticks get the fault input
    ``code``, ``nan_at`` ticks a NaN wrench. Returns commands (n, 10), held (n,)."""
    robot = step.robot
    step.restart(robot.q_home)
    q, qb = np.asarray(robot.q_home, float), np.zeros(3)
    x, cmds, held = np.zeros(step.shape), [], []
    tare = int(round(float(step.safety.tare_time) / step.config.ts))
    for k in range(n):
        h = np.zeros(6) if k < tare else np.asarray(push)
        if k in nan_at:
            h = np.full(6, np.nan)
        compiled_step.pack_inputs(robot, q, h_ext=h, q_base=qb, fault=code * (k in fault_at), out=x)
        y = step(x)
        cmds.append(y[:10].copy())
        held.append(step.held(y))
        q = q + y[:7] * step.config.ts
        qb = qb + np.asarray(plants.base_twist_world(qb, y[7:10])) * step.config.ts
    return np.array(cmds), np.array(held)


@pytest.mark.parametrize("fault", ["stale", "nonfinite", "overrun", "not_ok", "restart"])
def test_every_fault_stops_within_the_deceleration_bound(compiled, fault):
    """Mid-motion, each fault brings the commands to zero at no more than the
    acceleration bound (never in one step), holds them until the fault has been clear
    for ``clear_time``, then ramps back, again within the bound."""
    ts, sp = compiled.config.ts, compiled.safety
    window = set(range(600, 900))
    if fault == "not_ok":  # the step itself refuses a NaN measurement
        cmds, held = _drive(compiled, 1300, nan_at=window)
    else:
        code = {"stale": 1, "nonfinite": 2, "overrun": 3, "restart": 5}[fault]
        cmds, held = _drive(compiled, 1300, fault_at=window, code=code)
    dmax = np.r_[np.full(7, float(sp.qddot_max)), np.asarray(sp.base_acc_max)] * ts
    diffs = np.abs(np.diff(np.vstack([np.zeros(10), cmds]), axis=0))
    assert np.all(diffs <= dmax * (1 + 1e-5) + 1e-12), diffs.max(axis=0) / dmax
    speed = np.abs(cmds).max(axis=1)
    assert speed[599] > 0.1, "moving when the fault comes"
    assert speed[600] > 0.9 * speed[599], "no step to zero"
    stop = 600 + int(np.ceil(np.max(np.abs(cmds[599]) / dmax))) + 1
    assert stop < 900 and np.all(speed[stop:900] == 0), "stopped within the bound's time"
    clear = int(np.ceil(float(sp.clear_time) / ts - 1e-6))
    assert held[600 : 900 + clear].all() and np.all(speed[900 : 900 + clear] == 0)
    assert not held[900 + clear + 1 :].any() and speed[-1] > 0.1, "ramps back"


def test_tcp_speed_cap(compiled):
    """A 50 N push gave 0.88 m/s at the TCP; with the layer the TCP's speed, by finite
    differences of its world position under the commands, stays within 0.25 m/s."""
    robot, ts = compiled.robot, compiled.config.ts
    cmds, _ = _drive(compiled, 1500, push=(50.0, 30.0, 0.0, 0.0, 0.0, 0.0))
    q, qb, speeds = np.asarray(robot.q_home, float), np.zeros(3), []
    for c in cmds:
        p0 = np.asarray(kinematics.tcp_pose_world(robot, jnp.asarray(q), jnp.asarray(qb))[0])
        q = q + c[:7] * ts
        qb = qb + np.asarray(plants.base_twist_world(qb, c[7:])) * ts
        p1 = np.asarray(kinematics.tcp_pose_world(robot, jnp.asarray(q), jnp.asarray(qb))[0])
        speeds.append(np.linalg.norm(p1 - p0) / ts)
    speeds = np.array(speeds)
    assert speeds.max() <= float(compiled.safety.v_tcp_max) * 1.01, speeds.max()
    assert speeds.max() > 0.2, "the cap is reached"


def random_operator_counts(
    robot, n_ops, seconds, seed=0, plant=None, dtype=DTYPE, object_limits=True
):
    """Random hand operators in batch (kinematic plant unless ``plant``): counts of
    joint-limit violations, non-finite commands, and samples with the TCP sphere closer
    to an object than d_min minus round-off. Shared with benchmarks/safety_sweep.py."""
    config = jc.ControllerConfig.paper("operator", object_limits=object_limits)
    params = jc.ControllerParams.paper("operator", dtype=dtype)
    ts, n = config.ts, int(round(seconds / config.ts))
    eps = float(jnp.finfo(dtype).eps)
    lo, hi = jnp.asarray(robot.q_lo, dtype), jnp.asarray(robot.q_hi, dtype)
    d_min = float(params.distance.d_min)

    def record(s):
        bad = (s.q > hi + 8 * eps * jnp.abs(hi)) | (s.q < lo - 8 * eps * jnp.abs(lo))
        finite = jnp.all(jnp.isfinite(s.out.qdot)) & jnp.all(jnp.isfinite(s.out.xdot_base))
        close = jnp.any(s.out.diag.distance < d_min - 1e3 * eps)
        return jnp.stack([jnp.sum(bad), (~finite).astype(jnp.int32), close.astype(jnp.int32)])

    kw = {} if plant is None else {"plant": plant}
    rollout = make_rollout(robot, config, record=record, jit=False, **kw)
    q0 = jnp.asarray(robot.q_home, dtype)
    p0 = kinematics.tcp_pose_world(robot, q0, jnp.zeros(3, dtype))[0]

    @jax.jit
    def run(keys):
        def one(key):
            sc = operators.random_scenario(key, n, ts, p0)
            sc = jax.tree.map(lambda x: jnp.asarray(x, dtype), sc)
            return jnp.sum(rollout(params, sc, q0, jnp.zeros(3, dtype)), axis=0)

        return jnp.sum(jax.vmap(one)(keys), axis=0)

    counts = np.asarray(run(jax.random.split(jax.random.key(seed), n_ops)))
    return {
        "joint_limit_violations": int(counts[0]),
        "nonfinite_commands": int(counts[1]),
        "closer_than_d_min": int(counts[2]),
        "operators": n_ops,
        "seconds": seconds,
        "samples": n_ops * n,
    }


def test_random_operators_in_batch(lwr):
    """64 random operators x 10 s (CI's share of benchmarks/safety_sweep.py)."""
    got = random_operator_counts(lwr, 64, 10.0)
    assert got["joint_limit_violations"] == 0, got
    assert got["nonfinite_commands"] == 0, got
    assert got["closer_than_d_min"] == 0, got


EPS = 1e-9 if X64 else 1e-5  # [m/s], [m]: round-off and the one-sample linearization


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
        assert np.all(approach <= allowed + EPS), (approach, allowed)
        assert 0 <= float(scale) <= 1
        np.testing.assert_allclose(out, float(scale) * np.asarray(qdot), **tol(f32=1e-6))


def test_object_bound_stops_the_sphere_at_d_min_where_the_constraint_is_off(lwr):
    """Push the TCP toward the base body with the distance constraint off: the arm
    runs the sphere into the body, unless the object bound (the robot's) is on."""
    params = jc.ControllerParams.paper("distance", dtype=DTYPE)
    q0 = jnp.asarray(lwr.q_home, DTYPE)
    n = 12000
    scenario = operators.twist_profile(n, 1e-3, axis=0, speed=-0.1, t_reverse=100.0)
    d_min = float(params.distance.d_min)
    closest = {}
    for on in (False, True):
        config = jc.ControllerConfig(constraints=("singularity",), object_limits=on)
        rollout = make_rollout(lwr, config, record=lambda s: s.out.diag.distance.min())
        closest[on] = float(np.min(rollout(params, scenario, q0, jnp.zeros(3, DTYPE))))
    assert closest[False] < d_min - 0.01, "without the bound the sphere enters the body"
    assert closest[True] >= d_min - EPS, closest
