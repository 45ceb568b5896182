"""The full controller step against the NumPy float64 reference, and its contracts."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcollab as jc
from jaxcollab import geometry
from jaxcollab.reference import reference_for

from helpers import DTYPE, MODELS, X64, count_compilations, tol
from scenarios import extend_then_retract, out_at, rollout

LWR = MODELS / "mobile_lwr4.xml"
UR = MODELS / "ur_offset6.xml"


@pytest.fixture(scope="module")
def lwr_objects(lwr):
    """The robot with extra world- and base-attached objects of every kind."""
    robot = lwr
    extra = [
        geometry.HalfSpace(normal=np.array([1.0, 0, 0]), offset=np.array(1.6), frame="world"),
        geometry.Sphere(center=np.array([1.0, 0.5, 1.6]), radius=np.array(0.1), frame="world"),
        geometry.Capsule(
            p0=np.array([0.6, -0.5, 0.0]),
            p1=np.array([0.9, -0.4, 1.0]),
            radius=np.array(0.05),
            frame="base",
        ),
    ]
    return robot.with_objects(
        robot.objects + tuple(extra), robot.object_names + ("wall", "ball", "post")
    )


# The diagnostics each constraint shows, by key (out.diag.measures[constraint][key]).
MEASURED = {"s": "singularity", "mu": "manipulability", "beta": "manipulability"}
MEASURED |= {"m": "manipulability", "distance": "distance", "dtheta": "angular"}
MEASURED |= {"p_obj": "distance", "p_sphere": "distance"}


def params_for(kind="operator", **kw):
    return jc.ControllerParams.paper(kind, dtype=DTYPE, **kw)


CASES = {  # every deactivation rule offered: "real" (the spec's) and "last" (extension),
    # confirmed over 50 ms (the default) or on one sample (the paper's rule)
    "paper": (jc.ControllerConfig(ts=5e-3), 0),
    "paper_unconfirmed": (jc.ControllerConfig(ts=5e-3, deactivation_confirm=0), 0),
    "paper_last": (jc.ControllerConfig(ts=5e-3, deactivation_start="last"), 0),
    "min_ray_compensated": (
        jc.ControllerConfig(
            ts=5e-3, merge="min", axis_distance="ray", compensate_base_rotation=True
        ),
        1,
    ),
    "no_deactivation_no_limits": (
        jc.ControllerConfig(ts=5e-3, deactivation=False, limit_velocities=False),
        2,
    ),
}


@pytest.mark.skipif(
    not X64, reason="trajectory comparison in float64; float32 is compared per sample below"
)
@pytest.mark.parametrize("case", sorted(CASES))
def test_rollout_matches_reference(lwr_objects, case):
    """Drive the arm into its constraints and back; every sample equals the reference."""
    config, axis = CASES[case]
    # Thresholds wide enough that every constraint activates in a short run.
    params = params_for(
        eps=0.3, m_th=0.09, m_min=0.05, d_th=0.25, dtheta_th=0.2, dtheta_max=0.6, T_deact=0.3
    )
    n = 400
    twists = extend_then_retract(n, 0.6, 1.0, axis=axis, ts=config.ts)
    twists[:, 5] = 0.8 * np.sign(twists[:, axis])  # yaw too, for the angular constraint
    q0 = np.asarray(lwr_objects.q_home)
    q_base = np.array([0.3, -0.2, 0.4])
    lwr = lwr_objects
    inputs, outs = rollout(lwr, params, config, q0, twists, q_base=q_base)
    ref = reference_for(LWR, lwr, params, config, q0)
    seen = set()
    for i in range(n):
        want = ref.step(np.asarray(inputs.q)[i], xdot_ref_base=twists[i], base_pose=q_base)
        got = out_at(outs, i)
        for key in ("qdot", "xdot_base", "a"):
            np.testing.assert_allclose(
                getattr(got, key), want[key], rtol=1e-7, atol=1e-8, err_msg=f"{key} at sample {i}"
            )
        d = got.diag
        keys = [
            "sigma_m",
            "lambda2",
            "mu",
            "beta",
            "m",
            "distance",
            "dtheta",
            "a_real",
            "a_each",
            "t_end",
            "qdot_scale",
            "base_scale",
        ]
        keys += ["a_virt", "q_virtual"] if config.deactivation else []  # else no virtual arm
        for key in keys:
            got_key = d.measure(MEASURED[key], key) if key in MEASURED else getattr(d, key)
            np.testing.assert_allclose(
                got_key, want[key], rtol=1e-7, atol=1e-8, err_msg=f"{key} at sample {i}"
            )
        seen |= {c for c, row in zip(config.names, want["a_real"]) if row.min() < 0.999}
        if np.any(d.ramping):
            seen.add("ramp")
    expected = set(config.names) | ({"ramp"} if config.deactivation else set())
    assert seen == expected, f"scenario must exercise every constraint: saw {seen}"
    if case in ("paper_last", "paper_unconfirmed"):  # the rule must matter in this scenario
        real = rollout(lwr, params, CASES["paper"][0], q0, twists, q_base=q_base)[1]
        assert np.abs(np.asarray(real.a) - np.asarray(outs.a)).max() > 1e-3


@pytest.mark.parametrize("model", ["lwr", "ur"])
def test_single_samples_match_reference(lwr_objects, model):
    """Random configurations and wrenches, one sample each, in the test dtype."""
    robot, path = (lwr_objects, LWR) if model == "lwr" else (jc.load_robot(UR), UR)
    config = jc.ControllerConfig()
    params = params_for(eps=0.3, m_th=0.12, d_th=0.3)
    rng = np.random.default_rng(1)
    lo, hi = np.asarray(robot.q_lo), np.asarray(robot.q_hi)
    for _ in range(30):
        q = rng.uniform(lo + 0.2, hi - 0.2)
        h = rng.normal(0, 10, 6)
        qb = rng.uniform(-1, 1, 3)
        state = jc.init(robot, params, robot.q_home, config)
        inputs = jc.ControllerInputs.create(jnp.asarray(q, DTYPE), h_ext=h, q_base=qb)
        _, out = jc.step(robot, params, state, inputs, config)
        ref = reference_for(path, robot, params, config, np.asarray(robot.q_home))
        want = ref.step(q, h_ext=h, base_pose=qb)
        scale = 1 + np.abs(want["qdot"]).max()
        np.testing.assert_allclose(out.qdot, want["qdot"], **tol(f64=1e-8, f32=2e-3 * scale))
        np.testing.assert_allclose(out.xdot_base, want["xdot_base"], **tol(f64=1e-8, f32=2e-3))
        np.testing.assert_allclose(out.a, want["a"], **tol(f64=1e-8, f32=2e-3))


def running_ramp_state(robot, params, config):
    """A state with every ramp of Eq. (21) running (as after a trigger at t = 0)."""
    state = jc.init(robot, params, robot.q_home, config)
    d = state.deactivation
    return state._replace(
        step=jnp.asarray(100, jnp.int32),
        deactivation=d._replace(
            duration=jnp.full_like(d.duration, 2.0), a_start=jnp.full_like(d.a_start, 0.3)
        ),
    )


def test_non_finite_input_gives_zero_commands(lwr):
    config = jc.ControllerConfig()
    params = params_for()
    state = running_ramp_state(lwr, params, config)
    good = jc.ControllerInputs.create(jnp.asarray(lwr.q_home, DTYPE), h_ext=[5.0, 0, 0, 0, 0, 0])
    _, direct = jc.step(lwr, params, state, good, config)
    assert np.any(np.asarray(direct.diag.ramping)), "the ramps run: the state would change"
    for bad in (
        good._replace(q=good.q.at[2].set(jnp.nan)),
        good._replace(h_ext=good.h_ext.at[0].set(jnp.inf)),
        good._replace(xdot_ref_tool=good.xdot_ref_tool.at[5].set(jnp.nan)),
        good._replace(q_base=good.q_base.at[1].set(-jnp.inf)),
    ):
        s1, out = jc.step(lwr, params, state, bad, config)
        assert not bool(out.ok)
        assert np.all(np.asarray(out.qdot) == 0) and np.all(np.asarray(out.xdot_base) == 0)
        assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(out))
        for a, b in zip(jax.tree.leaves(s1.deactivation), jax.tree.leaves(state.deactivation)):
            np.testing.assert_array_equal(a, b)
        # The state stays usable: the next good sample commands what it would have
        # (one sample later on the ramp).
        _, after = jc.step(lwr, params, s1._replace(step=state.step), good, config)
        np.testing.assert_allclose(after.qdot, direct.qdot, **tol())
        assert bool(after.ok) and np.abs(np.asarray(after.qdot)).max() > 0


def test_unvalidated_bad_params_give_zero_commands(lwr):
    """Parameters built under jit/vmap are not validated: step flags them instead."""
    config = jc.ControllerConfig()
    p = params_for()
    state = jc.init(lwr, p, lwr.q_home, config)
    inputs = jc.ControllerInputs.create(jnp.asarray(lwr.q_home, DTYPE), h_ext=[5.0, 0, 0, 0, 0, 0])
    for bad in (p.replace(lambda_max=0.0), p.replace(B=jnp.zeros(6)), p.replace(m_min=1.0)):
        _, out = jc.step(lwr, bad, state, inputs, config)
        assert not bool(out.ok)
        assert np.all(np.asarray(out.qdot) == 0) and np.all(np.asarray(out.xdot_base) == 0)


def test_shapes_and_config_mismatch_fail_clearly(lwr):
    config = jc.ControllerConfig()
    p = params_for()
    state = jc.init(lwr, p, lwr.q_home, config)
    q = jnp.asarray(lwr.q_home, DTYPE)
    with pytest.raises(ValueError, match=re.escape("xdot_ref_base has shape (); expected (6,)")):
        jc.ControllerInputs.create(q, xdot_ref_base=0.01)
    with pytest.raises(ValueError, match=re.escape("h_ext has shape (1,); expected (6,)")):
        jc.ControllerInputs.create(q, h_ext=[1.0])
    with pytest.raises(ValueError, match=re.escape("q has shape (6,); expected (7,)")):
        jc.ControllerInputs.create(q[:6], robot=lwr)
    bad = jc.ControllerInputs.create(q)._replace(q=q[:6])
    with pytest.raises(ValueError, match=re.escape("inputs.q has shape (6,); expected (7,)")):
        jc.step(lwr, p, state, bad, config)
    with pytest.raises(ValueError, match=re.escape("state holds 4 constraints but config has 1")):
        jc.step(
            lwr,
            p,
            state,
            jc.ControllerInputs.create(q),
            jc.ControllerConfig.paper("manipulability"),
        )
    with pytest.raises(ValueError, match="R_ref must be a 3x3 rotation matrix"):
        jc.init(lwr, p, lwr.q_home, config, R_ref=np.diag([1.0, 1.0, -1.0]))


def test_a_in_unit_interval_and_base_still_far_from_constraints(lwr):
    config = jc.ControllerConfig()
    inputs, outs = rollout(
        lwr, params_for(), config, lwr.q_home, extend_then_retract(300, 0.05, 0.15, axis=1)
    )
    a = np.asarray(outs.a)
    assert np.all((a >= 0) & (a <= 1))
    assert np.all(a == 1) and np.all(np.asarray(outs.xdot_base) == 0), "local work: base still"


def test_velocity_limits_scale_uniformly(lwr):
    config = jc.ControllerConfig(joint_limits=False)  # the position-limit clip: test_safety.py
    params = params_for()
    state = jc.init(lwr, params, lwr.q_home, config)
    fast = jc.ControllerInputs.create(
        jnp.asarray(lwr.q_home, DTYPE), xdot_ref_base=[3.0, 0, 2, 0, 0, 0]
    )
    unlimited = jc.ControllerConfig(limit_velocities=False, joint_limits=False)
    _, out = jc.step(lwr, params, state, fast, unlimited)
    _, lim = jc.step(lwr, params, state, fast, config)
    s = float(lim.diag.qdot_scale)
    assert 0 < s < 1
    np.testing.assert_allclose(lim.qdot, s * np.asarray(out.qdot), **tol(f32=1e-4))
    assert np.all(np.abs(np.asarray(lim.qdot)) <= np.asarray(lwr.qdot_max) * (1 + 1e-5))


def test_base_rotation_compensation_keeps_tcp_twist(lwr):
    """With compensation the TCP's world twist is xdot: arm share + base share (rigid)."""
    config = jc.ControllerConfig(constraints=("angular",), compensate_base_rotation=True)
    params = params_for(dtheta_th=0.0, dtheta_max=0.4)
    R_ref = np.asarray(jc.spatial.rot_z(jnp.asarray(0.2)))  # deviation 0.2 rad: a_wz = 0.5
    state = jc.init(
        lwr,
        params,
        lwr.q_home,
        config,
        R_ref=R_ref @ np.asarray(jc.tcp_pose(lwr, jnp.asarray(lwr.q_home))[1]),
    )
    xdot_ref = jnp.asarray([0.05, -0.02, 0.0, 0.0, 0.0, 0.3], DTYPE)
    inputs = jc.ControllerInputs.create(jnp.asarray(lwr.q_home, DTYPE), xdot_ref_base=xdot_ref)
    _, out = jc.step(lwr, params, state, inputs, config)
    a_wz = float(out.a[5])
    assert 0.05 < a_wz < 0.95
    J = jc.tcp_jacobian(lwr, inputs.q)
    v_arm = np.asarray(J @ out.qdot)
    vx, vy, wz = np.asarray(out.xdot_base)
    r = np.asarray(out.diag.p_tcp)
    v_base = np.array([vx - wz * r[1], vy + wz * r[0], 0, 0, 0, wz])
    np.testing.assert_allclose(v_arm + v_base, xdot_ref, **tol(f64=1e-9, f32=1e-4))


def test_vmap_over_params_equals_loop(lwr):
    config = jc.ControllerConfig()
    base = params_for(eps=0.3, m_th=0.12)
    m_th = jnp.linspace(0.09, 0.15, 4, dtype=DTYPE)
    batch = jax.vmap(lambda v: base.replace(m_th=v))(m_th)
    state = jc.init(lwr, base, lwr.q_home, config)
    inputs = jc.ControllerInputs.create(
        jnp.asarray(lwr.q_home, DTYPE) + 0.3, h_ext=[10.0, 5, 0, 0, 0, 1]
    )
    _, outs = jax.vmap(jc.step, in_axes=(None, 0, None, None, None))(
        lwr, batch, state, inputs, config
    )
    for i in range(4):
        _, one = jc.step(lwr, base.replace(m_th=m_th[i]), state, inputs, config)
        for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(out_at(outs, i))):
            np.testing.assert_allclose(a, b, **tol(f64=1e-12, f32=1e-5))
    assert len(set(np.round(np.asarray(outs.a[:, 0]), 6))) > 1, "m_th must matter here"


def test_new_parameter_values_do_not_recompile(lwr):
    config = jc.ControllerConfig()
    p = jc.ControllerParams.paper()  # the README's path: default dtype
    state = jc.init(lwr, p, lwr.q_home, config)
    inputs = jc.ControllerInputs.create(jnp.asarray(lwr.q_home, DTYPE))
    jax.block_until_ready(jc.step(lwr, p, state, inputs, config))
    with count_compilations() as n:
        for v in (0.05, 0.07):
            jax.block_until_ready(
                jc.step(lwr, p.replace(m_th=jnp.asarray(v, DTYPE)), state, inputs, config)
            )
    assert n["n"] == 0
    with count_compilations() as n:  # the counter works: a new structure compiles
        jc.step(lwr, p, state, inputs, jc.ControllerConfig(merge="min"))
    assert n["n"] >= 1


def profile(n, ts, *segments):
    """Base-frame x-velocity reference: ``segments`` of (start time [s], speed [m/s]),
    each reached by a 0.5 s linear ramp."""
    t = np.arange(n) * ts
    v = np.zeros(n)
    for t0, speed in segments:
        prev = v.copy()
        w = np.clip((t - t0) / 0.5, 0, 1)
        v = np.where(t >= t0, prev[np.searchsorted(t, t0)] * (1 - w) + speed * w, prev)
    twists = np.zeros((n, 6))
    twists[:, 0] = v
    return t, twists


# Manipulability falls monotonically along this path. (The LWR4's sigma_m has a local
# minimum along +x near eps, where the virtual arm already triggers while extending.)
@pytest.mark.parametrize("experiment", ["manipulability"])
def test_deactivation_frees_a_locked_direction(lwr, experiment):
    """Drive into the constraint, reverse: a ramps back to 1 within T_deact (Eq. 21)."""
    config = jc.ControllerConfig.paper(experiment)
    params = params_for(experiment)
    T = float(params.deactivation.T_deact)
    t, twists = profile(12000, config.ts, (0.0, 0.1), (6.0, -0.1))
    _, outs = rollout(lwr, params, config, lwr.q_home, twists)
    a, base = np.asarray(outs.a[:, 0]), np.abs(np.asarray(outs.xdot_base)).max(axis=1)
    ramping = np.asarray(outs.diag.ramping[:, 0, 0])
    assert np.all((a >= 0) & (a <= 1))
    active = np.flatnonzero(a < 1)
    assert active.size and t[active[0]] < 6.0, "the constraint activates while extending"
    assert np.all(base[: active[0]] < 1e-9), "the base is still until then"
    assert a[t < 6.0].min() < 0.7 and base[t < 6.0].max() > 0.03, "the base takes over"
    start = np.flatnonzero(ramping & (t >= 6.0))[0]
    assert t[start] < 6.6, "reversing the reference triggers the deactivation"
    end = start + int(round(T / config.ts))
    assert np.all(ramping[start:end]), "the ramp runs for T_deact"
    ulp = 1e-12 if X64 else 1e-6
    assert np.all(np.diff(a[start:end]) >= -ulp), "the ramp rises monotonically"
    assert a[end - 1] > 0.999, "a is back to 1 within T_deact"
    # Eq. (21) then returns a_r, which may still sit just inside the band; it re-triggers.
    after = a[end + 2 :]
    assert after.min() > 0.95 and np.all(np.diff(after) >= -ulp)
    assert np.all(a[-1000:] == 1) and np.all(base[-1000:] < 1e-9), "arm only, base at rest"


def test_reversing_again_cancels_the_ramp(lwr):
    config = jc.ControllerConfig.paper("manipulability")
    params = params_for("manipulability")
    t, twists = profile(9000, config.ts, (0.0, 0.1), (6.0, -0.1), (6.8, 0.1))
    _, outs = rollout(lwr, params, config, lwr.q_home, twists)
    ramping = np.asarray(outs.diag.ramping[:, 0, 0])
    d = outs.diag
    on = np.flatnonzero(ramping & (t >= 6.0))
    assert on.size and t[on[0]] < 6.8, "the ramp started after the first reversal"
    # Once the reference points into the constraint again, the virtual arm is worse off
    # than the real one: the ramp is cancelled and a follows the real value. The second
    # reversal ramps in from 6.8 s and the cancellation waits deactivation_confirm
    # (50 ms): about 7.1 s in float64, a few ms later in float32 (seen: 7.103 s).
    later = (t > 7.2) & (t < 8.0)
    assert not np.any(ramping[later])
    # (float64 to round-off: the diagnostics' a_real is computed apart, and under the
    # float64 pass's unoptimized machine code, conftest.FAST_COMPILE, it may differ in
    # the last bit; float32, optimized: bitwise.)
    np.testing.assert_allclose(
        np.asarray(d.a_each[later, 0, 0]),
        np.asarray(d.a_real[later, 0, 0]),
        **tol(f64=1e-14, f32=0),
    )
    np.testing.assert_array_equal(
        np.asarray(d.t_end[later, 0, 0]), np.asarray(d.t_start[later, 0, 0])
    )


@pytest.mark.skipif(not X64, reason="mixing dtypes needs x64 enabled")
def test_dtype_follows_the_inputs(lwr):
    """float32 params and inputs compute in float32 even with x64 on (MJCF data is f64)."""
    p = jc.ControllerParams.paper(dtype=jnp.float32)
    state = jc.init(lwr, p, lwr.q_home)
    inputs = jc.ControllerInputs.create(
        jnp.asarray(lwr.q_home, jnp.float32), h_ext=[1.0, 0, 0, 0, 0, 0]
    )
    new_state, out = jc.step(lwr, p, state, inputs, jc.ControllerConfig())
    floats = [x for x in jax.tree.leaves((new_state, out)) if jnp.issubdtype(x.dtype, jnp.floating)]
    assert floats and all(x.dtype == jnp.float32 for x in floats)


@pytest.mark.parametrize("seed", range(3))
def test_values_in_unit_interval_and_commands_finite(lwr_objects, seed):
    """Random valid parameters, configurations (limits included) and wrenches."""
    rng = np.random.default_rng(seed)
    robot = lwr_objects
    config = jc.ControllerConfig(
        axis_distance=("paper", "ray", "paper")[seed], merge=("product", "min", "product")[seed]
    )
    lo, hi = np.asarray(robot.q_lo), np.asarray(robot.q_hi)
    for _ in range(20):
        m_min, d_min, th = rng.uniform(0, 0.1), rng.uniform(1e-3, 0.1), rng.uniform(0, 1)
        params = params_for(
            eps=rng.uniform(0.01, 0.5),
            lambda_max=rng.uniform(0.01, 0.5),
            m_min=m_min,
            m_th=m_min + rng.uniform(1e-3, 0.1),
            alpha=rng.uniform(0, 1),
            d_min=d_min,
            d_th=d_min + rng.uniform(1e-3, 0.3),
            dtheta_th=th,
            dtheta_max=th + rng.uniform(1e-3, 1),
            T_deact=rng.uniform(0.01, 3),
        )
        q = np.where(rng.uniform(size=robot.nj) < 0.2, hi, rng.uniform(lo, hi))
        state = jc.init(robot, params, rng.uniform(lo, hi), config)
        inputs = jc.ControllerInputs.create(
            jnp.asarray(q, DTYPE),
            h_ext=rng.normal(0, 300, 6),
            xdot_ref_tool=rng.normal(0, 1, 6),
            q_base=rng.normal(0, 1, 3),
        )
        for _ in range(2):  # the second sample sees the first one's ramps
            state, out = jc.step(robot, params, state, inputs, config)
            for v in (out.a, out.diag.a_real, out.diag.a_virt, out.diag.a_each):
                v = np.asarray(v)
                assert np.all((v >= 0) & (v <= 1)), v
            assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(out))
            assert np.all(np.abs(np.asarray(out.qdot)) <= np.asarray(robot.qdot_max) * (1 + 1e-5))


def test_far_offset_objects_do_not_lock_axes_in_any_dtype(lwr):
    """Round-off in |dp_i| must not lock an axis (Alg. 1 tolerance, float32 included)."""
    config = jc.ControllerConfig.paper("distance")
    p = params_for("distance")
    rng = np.random.default_rng(3)
    for _ in range(20):
        box = jc.geometry.Box(
            center=np.array([1.8 + rng.uniform(0, 1), 0.0, 1.2]),
            R=np.eye(3),
            half_size=np.array([0.1, 2.0, 2.0]),
            frame="world",
        )
        robot = lwr.with_objects((box,))
        q = np.asarray(lwr.q_home) + np.r_[rng.uniform(-0.3, 0.3), np.zeros(6)]
        state = jc.init(robot, p, q, config)
        inputs = jc.ControllerInputs.create(jnp.asarray(q, DTYPE), q_base=[0.0, 0.0, 0.0])
        _, out = jc.step(robot, p, state, inputs, config)
        assert float(out.diag.measures["distance"]["distance"][0]) > 0.3
        # The box faces B's x axis: only x may be constrained (and it is far: a = 1).
        np.testing.assert_array_equal(
            np.asarray(out.diag.measures["distance"]["d_axes"][0, 1:]), 1.0
        )


@pytest.mark.parametrize("turned", ["object", "base"])
def test_far_rotated_wall_locks_no_axis_under_the_ray_rule(lwr, turned):
    """A far wall turned about z (the box itself, or the base's yaw): under the ``ray``
    rule (the hardware path's, docs/safety.md) no axis is constrained at any angle."""
    config = jc.ControllerConfig.paper("distance", axis_distance="ray")
    p = params_for("distance")
    rng = np.random.default_rng(3)
    for _ in range(20):
        yaw = rng.uniform(-1, 1)
        R = np.asarray(jc.spatial.axis_angle(jnp.asarray([0.0, 0.0, 1.0]), jnp.asarray(yaw)))
        box = jc.geometry.Box(
            center=np.array([1.8 + rng.uniform(0, 1), 0.0, 1.2]),
            R=R if turned == "object" else np.eye(3),
            half_size=np.array([0.1, 2.0, 2.0]),
            frame="world",
        )
        robot = lwr.with_objects((box,))
        q = np.asarray(lwr.q_home) + np.r_[rng.uniform(-0.3, 0.3), np.zeros(6)]
        state = jc.init(robot, p, q, config)
        q_base = [0.0, 0.0, yaw if turned == "base" else 0.0]
        inputs = jc.ControllerInputs.create(jnp.asarray(q, DTYPE), q_base=q_base)
        _, out = jc.step(robot, p, state, inputs, config)
        assert float(out.diag.measures["distance"]["distance"][0]) > 0.3
        np.testing.assert_array_equal(
            np.asarray(out.diag.measures["distance"]["d_axes"][0]), 1.0, err_msg=f"yaw {yaw}"
        )


def test_paper_rule_locks_for_a_far_wall_seen_slightly_turned(lwr):
    """Why the hardware path uses ``ray``: under the paper's |dp_i| rule a wall 1.18 m
    away, with the base yawed 0.02 rad, constrains the sideways axis (|dp_y| ~ 2.4 cm is
    below d_th), so the base moves during local work; the ``ray`` rule does not."""
    box = jc.geometry.Box(
        center=np.array([2.3, 0.0, 1.2]),
        R=np.eye(3),
        half_size=np.array([0.1, 2.0, 2.0]),
        frame="world",
    )
    robot = lwr.with_objects((box,))
    p = params_for("distance")
    q = np.asarray(lwr.q_home)
    got = {}
    for rule in ("paper", "ray"):
        config = jc.ControllerConfig.paper("distance", axis_distance=rule)
        state = jc.init(robot, p, q, config)
        inputs = jc.ControllerInputs.create(jnp.asarray(q, DTYPE), q_base=[0.0, 0.0, 0.02])
        _, out = jc.step(robot, p, state, inputs, config)
        assert 1.0 < float(out.diag.measures["distance"]["distance"][0]) < 1.4
        got[rule] = np.asarray(out.diag.measures["distance"]["d_axes"][0])
    assert got["paper"][1] < 0.9, got
    np.testing.assert_array_equal(got["ray"], 1.0)


@pytest.mark.parametrize(
    "obj,message",
    [
        (
            jc.geometry.Sphere(center=np.zeros(3), radius=np.array(0.1), frame="World"),
            "frame must be 'base' or 'world', got 'World'",
        ),
        (
            jc.geometry.HalfSpace(normal=np.array([2.0, 0, 0]), offset=np.array(1.0)),
            "normal must be a unit vector",
        ),
        (
            jc.geometry.Capsule(p0=np.zeros(3), p1=np.ones(3), radius=np.array(-0.1)),
            "radius must be >= 0",
        ),
        (
            jc.geometry.Box(center=np.zeros(3), R=np.diag([1.0, 1, -1]), half_size=np.ones(3)),
            "R must be a rotation matrix",
        ),
    ],
)
def test_bad_objects_are_refused(lwr, obj, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        lwr.with_objects((obj,))
