"""The hardware path's tick through the compiled step on a kinematic plant, asserted on
what the robot applies (docs/safety.md): every fault stops the arm within the
acceleration bound and latches until the hand is off and a resume comes; the issue's
cases (a spike, a tare under a hand, a joint limit in closed loop, the speed caps);
and the random-fault sweep's CI share (benchmarks/safety_sweep.py runs 1,000 x 60 s)."""

import jax
import numpy as np
import props
import pytest

import jaxcollab as jc
from jaxcollab import hardware, kinematics, safety, sensing
from jaxcollab.realtime import compiled_step
from jaxcollab.sim import faults

from helpers import DTYPE, X64

TS = 1e-3
ROUNDOFF = 1e-6 if X64 else 2e-5  # of the acceleration ratio of what was sent (props.py)
RESUME = {name: i for i, name in enumerate(hardware.RESUME)}
BIAS = np.array([0.8, -0.5, 1.2, 0.02, -0.03, 0.01])


@pytest.fixture(scope="module")
def compiled(lwr):
    params = jc.ControllerParams.paper("operator", dtype=DTYPE)
    config = jc.ControllerConfig.paper("operator", axis_distance="ray", object_limits=True)
    state = jc.init(lwr, params, lwr.q_home, config)
    return compiled_step.CompiledStep(lwr, params, state, config, DTYPE)


def push_profile(n, force=(40.0, 0, 0, 0, 0, 0), start=300, ramp=100, release=None, grip=None):
    """A hand pushing ``force`` (tool frame) from ``start``, ramped in over ``ramp`` ticks;
    off between ``release`` and ``grip`` (ramped out over 50, back over 200 ticks)."""
    k = np.arange(n)
    g = np.clip((k - start) / ramp, 0, 1)
    if release is not None:
        g = np.where(k >= release, g * np.clip(1 - (k - release) / 50, 0, 1), g)
        g = np.where(k >= grip, np.clip((k - grip) / 200, 0, 1), g)
    return g[:, None] * np.asarray(force)[None]


def drive(step, h, code=None, resume=(), stall=(), restart=(), spike=None, ref=None):
    """The kinematic plant under the wrenches ``h`` (n, 6) plus the sensor's bias and
    noise; ``code``: the loop's watchdog code per tick; ``stall``: ticks the loop does
    not run (beyond 20 ms the robot zeroes its commands, and the next tick says so);
    ``restart``: ticks the robot restarts (CompiledStep.restart, code 5); ``spike``:
    {tick: wrench}. Returns what the robot applied (n, 10), the outputs (n, 15), the
    TCP's world pose per tick."""
    robot = step.robot
    n = h.shape[0]
    pose = jax.jit(lambda q, qb: kinematics.tcp_pose_world(robot, q, qb))
    step.start(robot.q_home)
    rng = np.random.default_rng(0)
    q, qb = np.asarray(robot.q_home, float), np.zeros(3)
    x, applied, ys, poses = np.zeros(step.shape), [], [], []
    sent, t_sent = np.zeros(10), 0
    code = np.zeros(n) if code is None else code
    for k in range(n):
        hk = h[k] + BIAS + rng.normal(0, 0.05, 6) * [1, 1, 1, 0.04, 0.04, 0.04]
        hk = (spike or {}).get(k, hk)
        p, R = pose(q, qb)
        poses.append((np.asarray(p), np.asarray(R)))
        if k in stall:
            cmd = sent if (k - t_sent) * TS <= faults.ROBOT_TIMEOUT else np.zeros(10)
            ys.append(ys[-1] if ys else np.zeros(robot.nj + 15))
        else:
            c = code[k]
            if k in restart:
                step.restart(q)
                c = hardware.WATCHDOG.index("restart")
            if (k - t_sent) * TS > faults.ROBOT_TIMEOUT:
                c = hardware.STALL
            r = ref[k] if ref is not None else None
            compiled_step.pack_inputs(
                robot, q, h_ext=hk, xdot_ref_tool=r, q_base=qb, fault=c, out=x, dt=TS,
                resume=k in resume,
            )  # fmt: skip
            y = step(x)
            ys.append(y.copy())
            cmd = sent = np.r_[y[:7], y[7:10]]
            t_sent = k
        applied.append(cmd.copy())
        q = q + cmd[:7] * TS
        c, s = np.cos(qb[2]), np.sin(qb[2])
        qb = qb + np.r_[c * cmd[7] - s * cmd[8], s * cmd[7] + c * cmd[8], cmd[9]] * TS
    return np.array(applied), np.array(ys), poses


def bound(step):
    return np.asarray(safety.step_max(step.robot, step.safety, TS))


def ratios(step, applied):
    """Each tick's change of what the robot applied, over the acceleration bound."""
    return np.abs(np.diff(np.vstack([np.zeros(10), applied]), axis=0)) / bound(step)


@pytest.mark.parametrize(
    "fault", ["stale", "nonfinite", "overrun", "clock", "stop", "restart", "stall", "spike"]
)
def test_every_fault_stops_within_the_bound_and_waits_for_the_reset(compiled, fault):
    """Mid-push, each fault brings what the robot applies to zero within the
    acceleration bound (never in one step, a robot restart and a stall of the loop
    longer than the robot's command timeout included), holds it there while the hand
    still pushes, and the arm moves again only after the hand was released and a
    resume came (ISO 13849-1's restart rule), ramping back within the bound."""
    n = 2200
    h = push_profile(n, release=1000, grip=1400)
    window = range(800, 900 if fault not in ("overrun", "restart", "spike") else 801)
    code = np.zeros(n)
    kw = {}
    if fault in ("stale", "nonfinite", "overrun", "clock", "stop"):
        code[list(window)] = hardware.WATCHDOG.index(fault)
    if fault == "nonfinite":
        kw["spike"] = {k: np.full(6, np.nan) for k in window}
    elif fault == "spike":
        kw["spike"] = {800: np.r_[1e100, 1e100, 1e100, 0, 0, 0]}
    elif fault == "restart":
        kw["restart"] = {800}
    elif fault == "stall":
        kw["stall"] = set(range(800, 840))  # 40 ms: the robot stops by itself at 20 ms
    applied, ys, _ = drive(compiled, h, code=code, resume={950, 1300}, **kw)
    r = ratios(compiled, applied)
    stall = np.zeros(n, bool)
    if fault == "stall":  # the robot's own stop, at its timeout: not a command received
        stall[800 + int(round(faults.ROBOT_TIMEOUT / TS))] = True
    assert r[~stall].max() <= 1 + ROUNDOFF, (r.max(axis=1).argmax(), r[~stall].max())
    speed = np.abs(applied).max(axis=1)
    assert speed[799] > 0.05, "moving when the fault comes"
    if fault != "stall":
        assert speed[800] > 0.8 * speed[799], "no step to zero"
    stop = 800 + int(np.ceil(np.max(np.abs(applied[799]) / bound(compiled)))) + 41
    assert np.all(speed[stop:1300] == 0), "stopped, and held while the hand pushes"
    latched = ys[:, compiled.robot.nj + 13] != 0
    why = "refused_tare" if fault == "restart" else "refused_hand"  # a re-tare under force
    assert latched[stop:1300].all() and ys[950, compiled.robot.nj + 14] == RESUME[why]
    assert ys[1300, compiled.robot.nj + 14] == RESUME["accepted"] and not latched[1301:].any()
    assert speed[-1] > 0.05, "moves again after the reset"


def test_a_resume_needs_the_stop_cleared_and_the_hand_off(compiled):
    """A resume during the fault, or within clear_time of its end, is refused; one with
    no stop latched is ignored; after the release it is accepted."""
    n = 1400
    h = push_profile(n, release=700, grip=5000)
    code = np.zeros(n)
    code[600:650] = hardware.WATCHDOG.index("stale")
    _, ys, _ = drive(compiled, h, code=code, resume={500, 620, 660, 900})
    outcome = ys[:, compiled.robot.nj + 14]
    assert outcome[500] == RESUME["not_stopped"] and outcome[620] == RESUME["refused_fault"]
    assert outcome[660] == RESUME["refused_fault"]  # cleared 10 ms ago < clear_time
    assert outcome[900] == RESUME["accepted"]


def test_auto_reset_resumes_once_clear(lwr):
    """With manual_reset off (``jaxcollab run --reset auto``) the stop resets once the
    fault has been clear for clear_time, with no resume."""
    params = jc.ControllerParams.paper("operator", dtype=DTYPE)
    config = jc.ControllerConfig.paper("operator", axis_distance="ray", object_limits=True)
    sp = safety.SafetyParams.create(DTYPE, lwr, manual_reset=0.0)
    n = 1200
    h = push_profile(n) + BIAS + np.random.default_rng(0).normal(0, 0.01, (n, 6))
    code = np.zeros(n)
    code[600:650] = hardware.WATCHDOG.index("stale")

    out, _ = props.layer_run(lwr, params, config, sp, h, fault=code)
    latched = out.latched
    assert latched[600:698].all() and not latched[701:].any()  # clear_time after 650
    assert np.abs(out.qdot[-1]).max() > 0.01, "moving again"
    sp_manual = safety.SafetyParams.create(DTYPE, lwr)
    out, _ = props.layer_run(lwr, params, config, sp_manual, h, fault=code)
    assert out.latched[600:].all() and not np.abs(out.qdot[700:]).any()


def _speeds(poses, points_tool):
    """Finite-difference speeds [m/s] of points fixed in the tool frame, and the TCP's
    angular speed [rad/s], from the world poses per tick."""
    lin, ang = [], []
    for (p0, R0), (p1, R1) in zip(poses[:-1], poses[1:]):
        x0, x1 = p0 + points_tool @ R0.T, p1 + points_tool @ R1.T
        lin.append(np.linalg.norm(x1 - x0, axis=1) / TS)
        # The angle from the skew part (arcsin), not the trace (arccos): at 5e-4 rad a
        # tick the trace of float32 matrices is round-off to 20 %.
        A = np.asarray(R1, float) @ np.asarray(R0, float).T
        vee = np.array([A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1]]) / 2
        ang.append(np.arcsin(min(np.linalg.norm(vee), 1.0)) / TS)
    return np.array(lin), np.array(ang)


@pytest.mark.parametrize("push", ["force", "torque"])
def test_speed_caps_hold_on_what_is_sent(compiled, push):
    """A 50 N push gave 0.88 m/s at the TCP; a 5 N m twist spins the tool. By finite
    differences of the world poses under the commands: the TCP within v_tcp_max, the
    tool's tip (0.15 m out) within v_point_max, the tool within w_tcp_max; each cap
    reached."""
    n = 1500
    force = (50.0, 30.0, 0, 0, 0, 0) if push == "force" else (0, 0, 0, 0, 0, 5.0)
    applied, _, poses = drive(compiled, push_profile(n, force))
    sp = compiled.safety
    lin, ang = _speeds(poses, np.r_[[[0.0, 0, 0]], np.asarray(sp.tool_points)])
    caps = np.r_[float(sp.v_tcp_max), float(sp.v_point_max)]
    assert np.all(lin <= caps * 1.001) and ang.max() <= float(sp.w_tcp_max) * 1.001
    reached = ang.max() / float(sp.w_tcp_max) if push == "torque" else (lin / caps).max()
    assert reached > 0.9, (lin.max(axis=0), ang.max())


@pytest.mark.parametrize("newtons", [1e100, 1e6, 1e4])
def test_a_spike_stops_the_arm_within_the_stop_distance(compiled, newtons):
    """The issue: 1e100 N for 5 ms raised no fault and the TCP then moved 0.72 m at the
    cap; one sample of 1e4 N moved it 3.8 mm, of 1e6 N 11.8 mm. Now a spike is a fault:
    the TCP travels at most the stop distance of the speed it had, then rests."""
    n = 1500
    h = push_profile(n)
    spike = {k: np.r_[newtons, newtons, newtons, 0, 0, 0] for k in range(800, 805)}
    applied, _, poses = drive(compiled, h, spike=spike)
    p = np.array([x[0] for x in poses])
    v = np.linalg.norm(p[800] - p[799]) / TS
    t_stop = np.max(np.abs(applied[799]) / bound(compiled)) * TS
    travel = np.linalg.norm(np.diff(p[800:], axis=0), axis=1).sum()
    assert v > 0.05 and travel <= 1.05 * v * t_stop / 2 + 1e-5, (travel, v * t_stop / 2)
    assert not np.abs(applied[1000:]).any()


def test_the_tare_under_a_20N_hand_refuses_and_holds(compiled):
    """The issue: a 20 N hand during the tare became the bias and the arm then drove
    itself 618 mm. Now nothing moves while the hand presses; once it lets go the tare
    completes, and the arm stays where it is."""
    n = 2500
    h = np.zeros((n, 6))
    h[:1000, 0] = 20.0
    applied, ys, poses = drive(compiled, h)
    tare = ys[:, compiled.robot.nj + 12]
    assert not np.abs(applied).any()
    assert np.all(tare[:1000] != 0) and np.any(tare[:1000] == sensing.TARE.index("refused_bias"))
    assert np.all(tare[1300:] == 0), "done once the hand is off"
    p = np.array([x[0] for x in poses])
    assert np.linalg.norm(p[-1] - p[0]) < 1e-9


def test_joint_limit_in_closed_loop_within_the_bound(compiled):
    """The issue: twisting the tool about an axis the base cannot take drives joint 6
    to its limit, where 94 ticks in 8 s exceeded the acceleration bound (9.9x). Now
    every change is within the bound and every joint inside its limits."""
    n = 6000
    ref = (
        np.tile([0, 0, 0, 0.8, 0.3, 0], (n, 1)) * np.clip((np.arange(n) - 300) / 300, 0, 1)[:, None]
    )
    robot = compiled.robot
    applied, _, _ = drive(compiled, np.zeros((n, 6)), ref=ref)
    q = np.asarray(robot.q_home) + np.cumsum(applied[:, :7], axis=0) * TS
    lo, hi = np.asarray(robot.q_lo), np.asarray(robot.q_hi)
    assert ratios(compiled, applied).max() <= 1 + ROUNDOFF
    assert np.all(q <= hi + 1e-9) and np.all(q >= lo - 1e-9)
    assert np.any(q >= hi - 0.02) or np.any(q <= lo + 0.02), "a limit is reached"


@pytest.mark.skipif(not X64, reason="the sweep runs in float64 (benchmarks/safety_sweep.py)")
def test_random_operators_with_random_faults(lwr):
    """CI's share of benchmarks/safety_sweep.py: random operators and random faults of
    every kind through the hardware tick with the paper's controller: 0 violations of
    what is sent, and the arm moved and was reset."""
    params = jc.ControllerParams.paper("operator")
    config = jc.ControllerConfig.paper("operator", axis_distance="ray", object_limits=True)
    sp = safety.SafetyParams.create(float, lwr)
    # 12 s at least: random_scenario's targets move continuously only when its segments
    # (0.14 of the run) outlast its 1.5 s ramps; shorter, the hand jumps (a wrench_rate).
    got = faults.sweep(lwr, params, config, sp, 4, 12.0, seed=3, events=8)
    bad = {
        k: got[k] for k in ("velocity", "acceleration", "speed", "position", "d_min", "nonfinite")
    }
    assert not any(bad.values()), got
    assert got["moving"] > 2000 and got["resumed"] > 0 and got["unexplained"] == 0, got


def test_the_sweeps_robot_timeout_is_judged_in_ticks():
    """The sweep's loop (its watchdog's ``stall``: restart from zero) and its robot (it
    has stopped) judge the command timeout by one exact rule: a silence of exactly
    ROBOT_TIMEOUT does not time out, one tick more does, at every time of a 60 s run.
    In float seconds a silence of 20 ticks read as past 20 ms at 42 % of the ticks
    (float64), and a copy fused into a multiply-add read it the other way: the sweep's
    loop sent zero to a robot still moving (180.9x the bound, docs/safety.md)."""
    k_sent = np.arange(0, 60_000, 7, dtype=np.int32)
    ticks = int(round(faults.ROBOT_TIMEOUT / TS))
    for gap in (ticks - 1, ticks, ticks + 1):
        late = jax.jit(faults.timed_out, static_argnums=2)(k_sent + gap, k_sent, TS)
        assert np.all(np.asarray(late) == (gap > ticks)), gap
