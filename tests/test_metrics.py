"""Rollout metrics on trajectories whose answers are known in closed form, and on real
rollouts (trimmed and full trajectories agree; gradients are finite)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcollab as jc
from jaxcollab import sim
from jaxcollab.sim import operators, scenario_generator
from jaxcollab.studies import metrics

from helpers import DTYPE, MODELS, X64, tol

TS = 1e-3


@pytest.fixture(scope="module")
def lwr():
    return jc.load_robot(MODELS / "mobile_lwr4.xml").astype(DTYPE)


def synthetic(n, *, xdot_base=None, a=None, qdot=None, q=None, ramping=None, nj=7):
    """A Trajectory with the given series and zeros (or ones for ``a``) elsewhere."""
    z = lambda shape: jnp.zeros(shape, DTYPE)
    diag = jc.Diagnostics(**{f: None for f in jc.Diagnostics._fields})._replace(
        xdot=z((n, 6)),
        sigma_m=jnp.ones(n, DTYPE),
        measures={
            "manipulability": {"m": jnp.ones(n, DTYPE)},
            "distance": {"distance": jnp.ones((n, 1), DTYPE)},
        },
        ramping=jnp.zeros((n, 2, 6), bool) if ramping is None else ramping,
    )
    out = jc.ControllerOutputs(
        qdot=z((n, nj)) if qdot is None else jnp.asarray(qdot, DTYPE),
        xdot_base=z((n, 3)) if xdot_base is None else jnp.asarray(xdot_base, DTYPE),
        a=jnp.ones((n, 6), DTYPE) if a is None else jnp.asarray(a, DTYPE),
        ok=jnp.ones(n, bool),
        diag=diag,
    )
    q = z((n, nj)) if q is None else q
    return sim.Trajectory(out, q, z((n, 3)), None, z((n, 3)), z((n, 3)), z((n, 6)))


def test_base_travel_of_constant_velocity():
    n, v = 1000, np.array([0.3, -0.4, 0.2])
    traj = synthetic(n, xdot_base=np.tile(v, (n, 1)))
    travel, turn = metrics.base_travel(traj, TS)
    np.testing.assert_allclose(travel, 0.5 * n * TS, **tol())  # |(0.3, -0.4)| = 0.5 m/s
    np.testing.assert_allclose(turn, 0.2 * n * TS, **tol())
    local = jnp.asarray(np.arange(n) < n // 4, DTYPE)
    np.testing.assert_allclose(metrics.base_travel(traj, TS, local)[0], 0.5 * n // 4 * TS, **tol())


def test_base_switches_counts_starts_and_stops():
    n = 4000
    moving = ((np.arange(n) // 1000) % 2 == 1).astype(float)  # moves in 1-2 s and 3-4 s
    traj = synthetic(n, xdot_base=np.stack([0.1 * moving, 0 * moving, 0 * moving], 1))
    np.testing.assert_allclose(metrics.base_switches(traj), 3.0, atol=1e-3)  # start, stop, start


def test_smoothness_of_a_constant_acceleration():
    n, acc = 500, 0.8
    t = np.arange(n) * TS
    traj = synthetic(n, xdot_base=np.stack([acc * t, 0 * t, 0 * t], 1))
    base_acc, base_jerk, arm_jerk = metrics.smoothness(traj, TS)
    np.testing.assert_allclose(base_acc, acc, rtol=1e-4)
    # Second differences of float32 velocities over Ts^2 amplify round-off: ~eps |v| / Ts^2.
    assert base_jerk < (1e-2 if X64 else 0.5) and arm_jerk < 1e-6


def test_base_jerk_at_the_base_rate_reads_only_transport():
    """The jerk of the commands a 25 ms base takes, at its own rate: 3 m/s^3 for a
    velocity growing as 1.5 t^2 (from before the local work ends at 0.5 s), where the same held commands seen at 1 kHz jump at
    every hold; only the samples outside local work count, 0 where there are none."""
    n, half, hold = 2000, 500, 25
    t = np.arange(n) * TS
    vx = np.where(t >= 0.4, 1.5 * (t - 0.4) ** 2, 0.0)  # jerk 3 m/s^3 from 0.4 s
    held = vx[(np.arange(n) // hold) * hold]  # what the base takes: a new command every 25 ms
    traj = synthetic(n)._replace(base_cmd=jnp.asarray(np.stack([held, 0 * t, 0 * t], 1), DTYPE))
    local = scenario_generator.local_work(n, TS, half * TS, DTYPE)
    np.testing.assert_array_equal(np.flatnonzero(np.asarray(local) == 0)[[0, -1]], [half, n - 1])
    np.testing.assert_allclose(
        metrics.base_jerk(traj, TS, hold, 1 - local), 3.0, rtol=1e-6 if X64 else 1e-3
    )
    assert metrics.base_jerk(traj, TS, 1, 1 - local) > 100 * 3.0  # the hold's steps at 1 kHz
    assert metrics.base_jerk(traj, TS, hold) < 3.0  # the still half dilutes the plain RMS
    assert float(metrics.base_jerk(traj, TS, hold, jnp.zeros(n, DTYPE))) < 1e-10


def test_joint_margin_is_the_closest_limit_as_a_fraction(lwr):
    lo, hi = np.asarray(lwr.q_lo), np.asarray(lwr.q_hi)
    q = (lo + hi) / 2 + np.zeros((3, lwr.nj))
    q[1, 2] = lo[2] + 0.1 * (hi[2] - lo[2])
    np.testing.assert_allclose(metrics.joint_margin(lwr, jnp.asarray(q, DTYPE)), 0.1, **tol())


def test_events():
    n = 1000
    a = np.ones((n, 6))
    a[200:300, 0] = 0.5  # active 0.2-0.3 s
    a[600:700, 5] = 0.9  # and 0.6-0.7 s
    ramping = np.zeros((n, 2, 6), bool)
    ramping[250:300, 1, 0] = True
    # studies.events' definition: back to 1 at 0.3 s and 0.7 s, two deactivations.
    t_act, n_act, n_deact = metrics.events(synthetic(n, a=a, ramping=ramping), TS)
    np.testing.assert_allclose([t_act, n_act, n_deact], [0.2, 2, 2], atol=1e-6)
    t_act, n_act, _ = metrics.events(synthetic(n), TS)
    np.testing.assert_allclose([t_act, n_act], [n * TS, 0], atol=1e-6)


@pytest.mark.parametrize("dip", [0.9995, 0.99])
def test_base_share_during_local_work_bounds_an_activation_there(dip):
    """The base's largest share over the local samples, read where the events read
    ``a`` (vx, vy, wz; not wx): a dip inside the local work past ``events.A_ON`` is an
    activation there, one that stays within it is none (an ``a`` crossing the end of the
    local work is the bound's known gap, docs/tuning.md)."""
    from jaxcollab.studies import events

    n = 1000
    a = np.ones((n, 6))
    a[200:300, 1] = dip  # vy, during the local work (the first 0.5 s)
    a[100:150, 3] = 0.5  # wx: the base takes no share of it
    a[700:800, 0] = 0.2  # vx, after the local work
    traj = synthetic(n, a=a)
    local = scenario_generator.local_work(n, TS, 0.5, DTYPE)
    share = metrics.base_share(traj, local)
    np.testing.assert_allclose(share, 1 - dip, **tol(f32=1e-6))
    t_act, n_act, _ = metrics.events(traj, TS)
    assert (float(t_act) < 0.5) == (float(share) > events.A_ON), (t_act, share)
    assert int(n_act) == (2 if share > events.A_ON else 1)


def test_the_studies_bound_the_base_share_at_an_activation():
    """Every committed study holds the local work free of activations with the events'
    own threshold (one fact: ``events.A_ON``)."""
    import pathlib

    from jaxcollab.studies import events, study_file

    root = pathlib.Path(__file__).resolve().parent.parent / "tuning"
    for path in sorted(root.glob("*.toml")):
        bound = study_file.load(path)["constraints"]["base_share_local"]
        assert bound == {"max": events.A_ON}, path


@pytest.fixture(scope="module")
def reach(lwr):
    """A real rollout: local work, then out of reach (the base takes over)."""
    config = jc.ControllerConfig.paper("operator")
    params = jc.ControllerParams.paper("operator", dtype=DTYPE)
    n = 4000
    p_bt, _ = jc.tcp_pose(lwr, lwr.q_home)
    p_wb, R_wb = jc.base_pose(lwr, jnp.zeros(3, DTYPE))
    p_start = p_wb + R_wb @ p_bt
    scenario = operators.reach_scenario(jax.random.key(0), n, TS, p_start, False)
    scenario = jax.tree.map(lambda x: jnp.asarray(x, DTYPE), scenario)
    local = scenario_generator.local_work(n, TS, 0.33 * n * TS, DTYPE)  # its far move then
    return lwr, config, params, scenario, local


def test_record_keeps_what_the_metrics_read(reach):
    robot, config, params, scenario, local = reach
    q0, qb0 = jnp.asarray(robot.q_home, DTYPE), jnp.zeros(3, DTYPE)
    full = sim.make_rollout(robot, config)(params, scenario, q0, qb0)
    trimmed = sim.make_rollout(robot, config, record=metrics.record)(params, scenario, q0, qb0)
    assert trimmed.out.diag.sigma is None and trimmed.h_ext is None
    assert trimmed.out.diag.measures.keys() == {"manipulability", "distance"}
    assert trimmed.out.diag.measures["distance"].keys() == {"distance"}
    m_full = metrics.evaluate(robot, full, TS, local)
    m_trim = metrics.evaluate(robot, trimmed, TS, local)
    # The same arithmetic in two programs: bitwise where optimized (the float32 pass); to
    # round-off under the float64 pass's unoptimized machine code (conftest.FAST_COMPILE;
    # seen: 1e-11 relative).
    same = lambda a, b: np.testing.assert_allclose(a, b, **tol(f64=1e-9, f32=0))
    jax.tree.map(same, m_full, m_trim)
    # The base takes over (the target is out of reach), after the local work.
    assert m_full.base_travel > 0.05 and m_full.n_activations >= 1
    assert 0.3 * n_seconds(scenario) < m_full.t_activation
    assert m_full.base_travel_local < 0.1 * m_full.base_travel
    assert bool(m_full.ok) and float(m_full.target_gap_rms) == 0  # no target given
    # The operator feels the base's take-over: tracking and jerk while it carries the tool.
    assert m_full.tracking_transport > m_full.tracking_rms > 0
    assert m_full.base_jerk_transport > m_full.base_jerk_rms > 0


def test_a_stiff_damping_that_barely_moves_shows_in_the_target_gap(reach):
    """Tracking is relative to Eq. (2)'s twist; the gap to the hand's target is not."""
    robot, config, params, scenario, local = reach
    q0, qb0 = jnp.asarray(robot.q_home, DTYPE), jnp.zeros(3, DTYPE)
    rollout = sim.make_rollout(robot, config, record=metrics.record)
    gaps, tracking = [], []
    for scale in (1.0, 20.0):
        p = params.replace(B=params.damping.B * scale)
        m = metrics.evaluate(robot, rollout(p, scenario, q0, qb0), TS, local, scenario.target_pos)
        gaps.append(float(m.target_gap_rms))
        tracking.append(float(m.tracking_rms))
    assert tracking[1] < tracking[0], tracking  # tracking alone rewards not moving
    assert gaps[1] > 2 * gaps[0] > 0, gaps


def n_seconds(scenario):
    return scenario.target_pos.shape[0] * TS


def test_tracking_error_is_round_off_while_nothing_limits_and_grows_with_a_held_base(reach):
    """While the operator works locally nothing limits the TCP and it moves as asked
    (Euler: an O(Ts) error); holding the base command for 25 ms (the paper's base)
    adds tracking error once the base moves."""
    robot, config, params, scenario, local = reach
    q0, qb0 = jnp.asarray(robot.q_home, DTYPE), jnp.zeros(3, DTYPE)
    errs = []
    for period in (1e-3, 25e-3):
        traj = sim.make_rollout(robot, config, base_period=period)(params, scenario, q0, qb0)
        dv, _ = metrics.tcp_twist_error(robot, traj)
        speed = jnp.linalg.norm(traj.out.diag.xdot[:-1, :3], axis=-1)
        quiet = np.asarray(local[:-1] > 0)
        assert float(jnp.max(speed[quiet])) > 0.01  # the TCP does move locally
        # 1e-3: a one-sample misalignment of the recorded twist gives ~2e-3 here.
        assert float(jnp.max(jnp.linalg.norm(dv[quiet], axis=-1))) < 1e-3
        errs.append(float(metrics.evaluate(robot, traj, TS, local).tracking_rms))
    assert errs[1] > errs[0], errs


def test_weighted_rejects_unknown_metrics():
    m = metrics.Metrics(*[jnp.ones(())] * len(metrics.Metrics._fields))
    assert float(metrics.weighted(m, {"base_travel": 2.0, "tracking_rms": 3.0})) == 5.0
    with pytest.raises(jc.InvalidStudy, match="unknown metric.*base_travle"):
        metrics.weighted(m, {"base_travle": 1.0})


def test_a_metric_of_a_constraint_outside_the_config_is_nan_and_refused(lwr):
    config = jc.ControllerConfig(constraints=("manipulability",))
    with pytest.raises(jc.InvalidStudy, match="distance_min reads the 'distance' constraint.*"):
        metrics.check_needs(["tracking_rms", "distance_min"], config)
    metrics.check_needs(["manipulability_min"], config)
    traj = synthetic(50)
    diag = traj.out.diag._replace(
        measures={"manipulability": traj.out.diag.measures["manipulability"]}
    )
    m = metrics.evaluate(lwr, traj._replace(out=traj.out._replace(diag=diag)), TS)
    assert float(m.manipulability_min) == 1 and m.distance_min.shape == (len(lwr.objects),)
    assert np.all(np.isnan(m.distance_min))
