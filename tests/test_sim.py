"""Closed-loop rollouts: vmap equals a loop, MJX equals MuJoCo C, the base command hold."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import jaxcollab as jc
from jaxcollab import presets, sim
from jaxcollab.sim import operators

from helpers import DTYPE, MODELS, X64, tol

LWR = MODELS / "mobile_lwr4.xml"
N = 3000


@pytest.fixture(scope="module")
def setup():
    robot = jc.load_robot(LWR)
    config = jc.ControllerConfig.paper("manipulability")
    params = jc.ControllerParams.paper("manipulability", dtype=DTYPE, m_th=0.08, m_min=0.05)
    return robot, config, params


def test_vmap_over_params_scenarios_and_states_equals_loop(setup):
    robot, config, params = setup
    rollout = sim.make_rollout(robot, config)
    m_th = jnp.asarray([0.07, 0.08, 0.09], DTYPE)
    batch = jax.vmap(lambda v: params.replace(m_th=v))(m_th)
    speeds = [0.1, 0.15, 0.2]
    scen = [operators.twist_profile(N, config.ts, speed=s, t_reverse=2.0) for s in speeds]
    scenarios = jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x, DTYPE) for x in xs]), *scen)
    q0 = jnp.stack([jnp.asarray(robot.q_home, DTYPE) + d for d in (0.0, 0.01, -0.01)])
    qb0 = jnp.zeros((3, 3), DTYPE)
    batched = jax.vmap(rollout)(batch, scenarios, q0, qb0)
    assert float(jnp.min(batched.out.a[:, :, 0])) < 0.9, "the constraint is exercised"
    for i in range(3):
        one = rollout(params.replace(m_th=m_th[i]), scen[i], q0[i], qb0[i])
        other = jax.tree.map(lambda x: x[i], batched)
        # The TCP's twist from the plant's rates: round-off relative to the rates.
        np.testing.assert_allclose(
            one.twist_tcp_world, other.twist_tcp_world, atol=1e-9 if X64 else 1e-5
        )
        one, other = one._replace(twist_tcp_world=None), other._replace(twist_tcp_world=None)
        # float32: the batched and the single program round differently, and the closed
        # loop carries that on past the constraint's onset (seen on AMD EPYC: 4.4e-4 in
        # a TCP twist of 0.12, 2.6e-3 relative, 874 of 21,000 values, after 2.6 s).
        # Its events may start a sample early or late (seen: an Eq. 21 ramp starting at
        # 2.299 s in one, 2.300 s in the other): the event leaves may differ there.
        t32 = dict(rtol=1e-2, atol=2e-3)
        events = ("ramping", "t_start", "t_end")
        for (path, a), b in zip(jax.tree_util.tree_leaves_with_path(one), jax.tree.leaves(other)):
            if not X64 and getattr(path[-1], "name", None) in events:
                # a few samples apart, and flags flipped for at most a few samples
                differ = (a != b) if a.dtype == bool else (np.abs(a - b) > 5 * config.ts)
                assert np.mean(np.any(differ, axis=tuple(range(1, a.ndim)))) <= 2e-3, path
                continue
            np.testing.assert_allclose(a, b, **(dict(rtol=1e-9, atol=1e-9) if X64 else t32))


def test_base_command_is_held(setup):
    robot, config, params = setup
    rollout = sim.make_rollout(robot, config, base_period=0.025)
    scenario = operators.twist_profile(N, config.ts, speed=0.2, t_reverse=2.0)
    traj = rollout(params, scenario, jnp.asarray(robot.q_home, DTYPE), jnp.zeros(3, DTYPE))
    cmd = np.asarray(traj.base_cmd)
    assert np.abs(cmd).max() > 0.01
    blocks = cmd.reshape(-1, 25, 3)
    np.testing.assert_array_equal(blocks, np.repeat(blocks[:, :1], 25, axis=1))
    np.testing.assert_array_equal(cmd[::25], np.asarray(traj.out.xdot_base)[::25])


def test_mjx_plant_matches_mujoco_c(setup):
    """The same closed loop with mj_step and the same controller: same trajectory. The
    arm's servos get what the LWR's joint interface would give them: the command plus
    ``position_gain`` times the gap to the integrated commands."""
    robot, config, params = setup
    model = mujoco.MjModel.from_xml_path(str(LWR))
    plant = sim.MjxPlant(model, robot, joint_limits=False)
    n = 2000
    scenario = operators.twist_profile(n, config.ts, speed=0.3, t_reverse=1.5)
    q0 = jnp.asarray(robot.q_home, DTYPE)
    traj = sim.make_rollout(robot, config, plant)(params, scenario, q0, jnp.zeros(3, DTYPE))

    m, d = plant.model, mujoco.MjData(plant.model)
    d.qpos[plant.at.arm_qpos] = np.asarray(robot.q_home)
    mujoco.mj_forward(m, d)
    state = jc.init(robot, params, robot.q_home, config)

    @jax.jit  # one call a sample: the controller and the base's world twist
    def control(state, q, qb, xdot_ref_base):
        inputs = jc.ControllerInputs.create(q, xdot_ref_base=xdot_ref_base, q_base=qb)
        state, out = jc.step(robot, params, state, inputs, config)
        return state, out.qdot, sim.base_twist_world(qb, out.xdot_base)

    q_c = np.zeros((n, robot.nj))
    q_ref = np.asarray(robot.q_home, float).copy()
    assert plant.position_gain > 0, "the joint position loop is on"
    for k in range(n):
        q, qb = d.qpos[plant.at.arm_qpos].copy(), d.qpos[plant.at.base_qpos].copy()
        q_c[k] = q
        state, qdot, base = control(
            state, jnp.asarray(q, DTYPE), jnp.asarray(qb, DTYPE), scenario.xdot_ref_base[k]
        )
        qdot = np.asarray(qdot, float)
        d.ctrl[plant.at.arm_act] = qdot + plant.position_gain * (q_ref - q)
        q_ref = np.clip(q_ref + qdot * config.ts, robot.q_lo, robot.q_hi)
        d.ctrl[plant.at.base_act] = np.asarray(base)
        mujoco.mj_step(m, d)
    assert float(np.min(np.asarray(traj.out.a[:, 0]))) < 0.99, "the constraint is exercised"
    # Documented tolerance: MJX and C MuJoCo agree to round-off per step (float64); the
    # closed loop adds nothing discontinuous here. float32: MJX's own precision.
    np.testing.assert_allclose(np.asarray(traj.q), q_c, atol=1e-8 if X64 else 2e-4)


def test_random_scenarios_are_pure_functions_of_the_key(setup):
    robot, config, _ = setup
    p0 = np.array([0.9, 0.0, 0.9])
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    a = jax.vmap(lambda k: operators.random_scenario(k, 2000, config.ts, p0))(keys)
    b = jax.vmap(lambda k: operators.random_scenario(k, 2000, config.ts, p0))(keys)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(x, y)
    assert a.target_pos.shape == (4, 2000, 3)
    assert not np.allclose(a.target_pos[0], a.target_pos[1])
    np.testing.assert_allclose(a.target_pos[:, 0], np.broadcast_to(p0, (4, 3)), atol=1e-6)


def test_host_twins_equal_the_jax_physics():
    """The loopback robot's NumPy physics (realtime.physics) against the rollout's JAX versions."""
    from jaxcollab.realtime import physics as host

    rng = np.random.default_rng(3)
    gains = presets.HAND_GAINS
    jgains = sim.HandGains(*(jnp.asarray(gains[k]) for k in sim.HandGains._fields))
    for _ in range(20):
        q_base, twist = rng.normal(size=3) * 2, rng.normal(size=3)
        np.testing.assert_allclose(
            host.base_twist_world(q_base, twist),
            sim.base_twist_world(jnp.asarray(q_base), jnp.asarray(twist)),
            **tol(f64=1e-12, f32=1e-5),
        )
        p, v, w, target = (rng.normal(size=3) for _ in range(4))
        R, R_target = (mujoco_rotation(rng) for _ in range(2))
        f, tau = host.hand_wrench(gains, p, np.asarray(R), v, w, target, np.asarray(R_target))
        want = sim.hand_wrench(jgains, *(jnp.asarray(x) for x in (p, R, v, w, target, R_target)))
        np.testing.assert_allclose(np.r_[f, tau], want, **tol(f64=1e-9, f32=1e-4))


def mujoco_rotation(rng):
    """A random rotation matrix, from a random unit quaternion by MuJoCo."""
    quat = rng.normal(size=4)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, quat / np.linalg.norm(quat))
    return R.reshape(3, 3)


@pytest.mark.once
def test_the_scenario_generator_draws_the_same_scenarios_in_float32_and_float64():
    """A float32 and a float64 study simulate the same hands (else their losses differ
    by the scenarios, not by round-off)."""
    from jaxcollab.sim import scenario_generator

    p0 = np.array([0.6, 0.0, 0.5])
    draw = lambda: jax.tree.map(np.asarray, scenario_generator.batch(3, 8, 500, 0.01, p0))
    with jax.enable_x64(False):
        (s32, l32) = draw()
    with jax.enable_x64(True):
        (s64, l64) = draw()
    assert s32.target_pos.dtype == np.float32 and s64.target_pos.dtype == np.float64
    np.testing.assert_allclose(s64.target_pos, s32.target_pos, atol=1e-6)
    np.testing.assert_allclose(s64.target_yaw, s32.target_yaw, atol=1e-6)
    np.testing.assert_array_equal(l64, l32)
    assert not np.allclose(s32.target_pos[0], s32.target_pos[1])


@pytest.mark.parametrize("p, block", [(0.5, 16), (0.25, 32), (1.0, 8)])
def test_the_scenario_generator_stratifies_local_only_with_the_corners(p, block):
    """Any ``block`` (8 / p) consecutive scenarios hold every corner local work only and,
    for p < 1, with a far target too; a fraction p of them is local only (their local
    work fills the horizon). A fraction that cannot be stratified is refused."""
    from jaxcollab.sim import scenario_generator

    spec = scenario_generator.ScenarioSpec(p_local_only=p)
    n = 200
    for seed, start in [(0, 0), (7, 5)]:
        _, local = scenario_generator.batch(seed, start + block, n, 0.05, np.zeros(3), spec)
        only = np.asarray(local).sum(axis=1)[start:] == n
        corner = (start + np.arange(block)) % 8
        assert only.mean() == p
        pairs = {(int(c), bool(o)) for c, o in zip(corner, only)}
        assert pairs == {(c, o) for c in range(8) for o in {True, p == 1.0}}
    with pytest.raises(jc.InvalidStudy, match="p_local_only"):
        scenario_generator.ScenarioSpec(p_local_only=0.3)
