"""Random operators and random faults, through the hardware path's tick, on a simulated
robot (``docs/safety.md``): what :func:`jaxcollab.hardware.step` sends, checked on
every tick against the position, velocity, acceleration and speed limits and ``d_min``.

Each operator is a random hand (:func:`jaxcollab.sim.operators.random_scenario`) on
the kinematic plant, with a wrist sensor that has a bias and noise, and a random
schedule of faults of every kind the loop and the layer know (:data:`KINDS`): the
link's (stale measurements, a future stamp, an overrun, a stall of the loop longer
than the robot's command timeout, a robot restart, a stop), the sensor's (NaN, a
spike, saturation, a jump, a frozen value) and the robot's (a joint that jumps or
freezes, drives that ignore the commands), and, at random, a hand pressing 20 N on
the tool during the first tare. The operator reacts as the reset rule asks: after a
protective stop, lets go of the tool, sends ``resume``, then takes hold again.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollab import controller, geometry, hardware, kinematics, safety, spatial
from jaxcollab.sim import operators, plants
from jaxcollab.sim.rollout import hand_wrench
from jaxcollab.types import ControllerInputs

#: The fault kinds, and the range of each one's duration [s].
KINDS = {
    "stale": (0.002, 0.2),  # no new measurement reaches the loop
    "clock": (0.001, 1.5),  # the robot's stamps ahead of the clock map
    "overrun": (0.001, 0.001),  # a step took too long
    "stall": (0.005, 0.1),  # the loop sends nothing (beyond 20 ms: the robot stops)
    "restart": (0.001, 0.001),  # the robot restarts (new epoch)
    "stop": (0.5, 2.0),  # SIGTERM or the end of the run, in the last 2 s
    "nonfinite": (0.001, 0.1),  # a NaN wrench
    "spike": (0.001, 0.001),  # one sample of 1e3-1e100 N
    "saturate": (0.005, 0.3),  # the force stuck at the sensor's range
    "wrench_jump": (0.05, 0.5),  # the sensor's offset jumps by 30-100 N
    "q_jump": (0.001, 0.001),  # one sample of a joint off by 0.05-1 rad
    "q_frozen": (0.05, 0.5),  # the joints sent stay as they were
    "wrench_frozen": (0.15, 0.5),  # the wrench sent stays exactly as it was
    "ignore": (0.05, 0.5),  # the drives apply zero whatever is commanded
}
NAMES = tuple(KINDS)
BIAS = np.array([0.8, -0.5, 1.2, 0.02, -0.03, 0.01])  # the sensor's [N, N m]
NOISE = np.array([0.05, 0.05, 0.05, 0.002, 0.002, 0.002])  # its standard deviations
ROBOT_TIMEOUT = 0.02  # the robot's command timeout [s]
STALE_AFTER = 5e-3  # the loop's watchdog [s]
REACT, LET_GO, GRIP = 0.3, 0.5, 0.2  # the operator: notices, lets go, takes hold [s]
HAND_MAX = (100.0, 10.0)  # the largest force [N] and torque [N m] of the hand


def timed_out(k, k_sent, ts):
    """Whether a command at tick ``k`` comes more than the robot's command timeout after
    the one sent at tick ``k_sent``: judged once, in whole ticks, for the loop (its
    watchdog's ``stall``: the commands restart from zero) and the robot (it has stopped)
    alike. In float seconds a silence of exactly the timeout reads either way with
    round-off (``k ts - k_sent ts``), and XLA may fuse one copy of the comparison into a
    multiply-add and not the other: the sweep's loop then restarted from zero while its
    robot still applied the last command (docs/safety.md)."""
    return k - k_sent > int(round(ROBOT_TIMEOUT / ts))


class Schedule(NamedTuple):
    kind: jax.Array  # (E,) index into NAMES
    t0: jax.Array  # (E,) start [s]
    t1: jax.Array  # (E,) end [s]
    value: jax.Array  # (E,) the kind's magnitude
    tare_push: jax.Array  # () 1: a hand presses 20 N during the first second


def schedule(key, seconds, events=12):
    """A random fault schedule (pure function of ``key``; ``vmap`` it)."""
    k = jax.random.split(key, 5)
    kind = jax.random.randint(k[0], (events,), 0, len(NAMES))
    lo, hi = (jnp.asarray([KINDS[n][i] for n in NAMES]) for i in (0, 1))
    t0 = jax.random.uniform(k[1], (events,), minval=1.0, maxval=seconds - 0.5)
    u = jax.random.uniform(k[2], (events,))
    t1 = t0 + lo[kind] + u * (hi[kind] - lo[kind])
    stop = kind == NAMES.index("stop")  # for good, and near the end (as SIGTERM)
    t0 = jnp.where(stop, seconds - 2.0 + 1.5 * u, t0)
    t1 = jnp.where(stop, seconds + 1.0, t1)
    value = jax.random.uniform(k[3], (events,))
    push = jax.random.uniform(k[4], ()) < 0.3
    return Schedule(kind, t0, t1, value, push.astype(jnp.int32))


class Counts(NamedTuple):
    """Per operator, over the whole run: violations on what is sent, and what happened."""

    velocity: jax.Array  # commands beyond a joint's or the base's velocity limit
    acceleration: jax.Array  # a command received differing from what the robot applied
    # the tick before by more than the acceleration bound
    speed: jax.Array  # a point's speed (at the robot's true joints) beyond its cap
    position: jax.Array  # ticks with a joint past its limit
    d_min: jax.Array  # ticks with the TCP sphere closer to an object than d_min
    nonfinite: jax.Array  # non-finite commands
    worst_acceleration: jax.Array  # the largest change / bound
    worst_speed: jax.Array  # the largest speed / cap
    closest: jax.Array  # the smallest distance minus d_min [m]
    moving: jax.Array  # ticks with a command above 1e-3
    latched: jax.Array  # ticks with a protective stop latched
    resumed: jax.Array  # resumes accepted
    detected: jax.Array  # ticks with a plausibility check failing
    unexplained: jax.Array  # of those, with no fault active within the last 0.5 s


class _Carry(NamedTuple):
    k: jax.Array
    s: object  # ControllerState
    f: hardware.SafetyState
    q: jax.Array  # the robot's true joints
    qb: jax.Array
    sent: jax.Array  # the last command sent
    applied: jax.Array  # what the robot applied last tick (timeout: zero)
    k_sent: jax.Array  # the tick it was sent
    meas: tuple  # the last measurement delivered (q, h)
    t_meas: jax.Array  # its stamp
    phase: jax.Array  # the operator: 0 holding, 1 noticed a stop, 2 let go, 3 taking hold
    timer: jax.Array
    p_prev: jax.Array
    R_prev: jax.Array
    counts: Counts


def make_sweep(
    robot,
    params,
    config,
    sp: safety.SafetyParams,
    seconds,
    ts=1e-3,
    events=12,
    trace=False,
    control=controller.step,
):
    """``run(key) -> Counts`` for one random operator of ``seconds`` (``vmap`` it);
    with ``trace``, ``(Counts, per-tick dict)`` for a look at one run. ``control``:
    the controller inside the layer (:func:`jaxcollab.step`; tests put a cheaper one)."""
    n = int(round(seconds / ts))
    nj = robot.nj
    lo, hi = np.asarray(robot.q_lo), np.asarray(robot.q_hi)
    limited = np.asarray(robot.limited) > 0
    qdot_max, base_max = np.asarray(robot.qdot_max), np.asarray(robot.base_vel_max)
    vel_max = np.r_[qdot_max, base_max]
    radius, d_min = safety.tcp_sphere(params)
    code = {name: hardware.WATCHDOG.index(name) for name in hardware.WATCHDOG}

    def tick(tool0, sched, k_noise, c: _Carry, sc):
        key = jax.random.fold_in(k_noise, c.k)
        dtype = c.q.dtype
        t = c.k.astype(dtype) * ts
        on = (sched.t0 <= t) & (t < sched.t1)
        first = (sched.t0 <= t) & (t < sched.t0 + ts)
        active = lambda name: jnp.any(on & (sched.kind == NAMES.index(name)))
        starts = lambda name: jnp.any(first & (sched.kind == NAMES.index(name)))
        value = lambda name: jnp.max(
            jnp.where(on & (sched.kind == NAMES.index(name)), sched.value, 0)
        )
        # The operator's hand and the sensor.
        p, R = kinematics.tcp_pose_world(robot, c.q, c.qb)
        # Positions 1 ms apart (not the rates, as sim.rollout's hand): here the hand is a
        # disturbance, and its float32 jitter part of what the safety layer must take.
        v = (p - c.p_prev) / ts
        w = spatial.rotation_vector(R @ c.R_prev.T) / ts
        R_target = spatial.rot_z(sc.target_yaw) @ tool0
        grip = jnp.select(
            [c.phase == 2, c.phase == 3, c.phase == 1],
            [jnp.maximum(0, 1 - c.timer / 0.05), jnp.minimum(1, c.timer / GRIP), 1.0],
            1.0,
        )
        h_world = hand_wrench(sc.hand, p, R, v, w, sc.target_pos, R_target)
        # A person pulls with at most HAND_MAX (the spring alone would pull a stopped arm
        # toward a target metres away with hundreds of newtons), and lets go of or takes
        # hold of that: the grip scales the clipped wrench, so 100 N goes in 50 ms (2,000
        # N/s, within the wrench rate check). Scaled before the clip, the spring's 275 N
        # released 5.5 N a tick: a wrench_rate on the let-go (docs/safety.md).
        h_world = grip * jnp.concatenate(
            [_clip_norm(h_world[:3], HAND_MAX[0]), _clip_norm(h_world[3:], HAND_MAX[1])]
        )
        push = (sched.tare_push > 0) & (t < 1.0)
        h_world = h_world.at[0].add(jnp.where(push, 20.0, 0))
        h = jnp.concatenate([R.T @ h_world[:3], R.T @ h_world[3:]])
        h = h + BIAS + NOISE * jax.random.normal(key, (6,), dtype)
        # The measurement's faults.
        q_m = c.q.at[0].add(jnp.where(starts("q_jump"), 0.05 + 0.95 * value("q_jump"), 0))
        q_m = jnp.where(active("q_frozen"), c.meas[0], q_m)
        h = jnp.where(active("wrench_frozen"), c.meas[1], h)
        h = h.at[:3].add(jnp.where(active("wrench_jump"), 30 + 70 * value("wrench_jump"), 0))
        h = h.at[0].set(jnp.where(active("saturate"), sp.wrench_range[0], h[0]))
        spike = 10.0 ** (3 + 97 * value("spike"))
        h = h.at[:3].set(jnp.where(starts("spike"), spike, h[:3]))
        h = jnp.where(active("nonfinite"), jnp.nan, h)
        # The link and the loop.
        stall = active("stall")
        delivered = ~active("stale") & ~stall
        q_in = jnp.where(delivered, q_m, c.meas[0])
        h_in = jnp.where(delivered, h, c.meas[1])
        dt = jnp.where(delivered, t - c.t_meas, 0)
        # The robot's command timeout, as the loop and the robot both judge it: a command
        # that comes past it finds the robot stopped.
        late = timed_out(c.k, c.k_sent, ts)
        watchdog = jnp.select(
            [
                late,
                active("stop"),
                starts("restart"),
                ~jnp.all(jnp.isfinite(h_in)),
                active("clock"),
                t - c.t_meas > STALE_AFTER,
                starts("overrun"),
            ],
            [
                code[k]
                for k in ("stall", "stop", "restart", "nonfinite", "clock", "stale", "overrun")
            ],
            0,
        )
        restart = starts("restart") & ~stall
        q_safe = jnp.where(jnp.all(jnp.isfinite(q_in)), q_in, c.q)
        s0 = controller.initial_state(kinematics.tcp_pose(robot, q_safe)[1], config, dtype)
        s = jax.tree.map(lambda a, b: jnp.where(restart, a, b), s0, c.s)
        f = jax.tree.map(
            lambda a, b: jnp.where(restart, a, b), hardware.restarted(c.f, q_safe), c.f
        )
        resume = (c.phase == 2) & (jnp.abs(c.timer - 0.2) < ts / 2)
        inputs = hardware.HardwareInputs(
            _inputs(q_in, h_in, c.qb, dtype), watchdog.astype(dtype), dt, resume.astype(dtype)
        )
        s1, f1, out = hardware.step(robot, params, sp, config, s, f, inputs, control)
        keep = lambda new, old: jax.tree.map(lambda a, b: jnp.where(stall, b, a), new, old)
        s1, f1 = keep(s1, s), keep(f1, f)
        cmd = jnp.where(stall, c.sent, jnp.concatenate([out.qdot, out.xdot_base]))
        before = jnp.where(late, 0, c.applied)
        applied = jnp.where(stall, jnp.where(late, 0, c.sent), cmd)
        # What is sent, checked.
        pts = safety.point_jacobians(robot, sp, c.q)
        speeds, w_speed = safety.point_speeds(pts, applied)
        speed_ratio = jnp.max(jnp.r_[speeds / pts.cap, (w_speed / pts.w_cap)[None]])
        speed_ratio = jnp.where(stall, 0, speed_ratio)  # nothing sent: checked when it is
        acc_ratio = jnp.max(jnp.abs(cmd - before) / safety.step_max(robot, sp, ts))
        acc_ratio = jnp.where(stall, 0, acc_ratio)
        p_base_world, R_base_world = kinematics.base_pose(robot, c.qb)
        objs = geometry.to_base(robot.objects, R_base_world, p_base_world)
        dist = geometry.contacts(objs, kinematics.tcp_pose(robot, c.q)[0], radius).distance
        closest = jnp.min(dist - d_min, initial=jnp.inf)
        past = limited & ((c.q > hi + 1e-9) | (c.q < lo - 1e-9))
        n_ = c.counts
        i = lambda b: b.astype(jnp.int32)
        detected = out.faults != 0
        recent = jnp.any(
            (sched.t0 <= t) & (t < sched.t1 + 0.5) & (sched.kind != NAMES.index("stop"))
        )
        recent |= push | (t < 1.5)
        counts = Counts(
            n_.velocity + i(jnp.any(jnp.abs(cmd) > vel_max * (1 + 1e-9))),
            n_.acceleration + i(acc_ratio > 1 + 1e-6),
            n_.speed + i(speed_ratio > 1 + 1e-6),
            n_.position + i(jnp.any(past)),
            n_.d_min + i(closest < -1e-6),
            n_.nonfinite + i(~jnp.all(jnp.isfinite(cmd))),
            jnp.maximum(n_.worst_acceleration, acc_ratio),
            jnp.maximum(n_.worst_speed, speed_ratio),
            jnp.minimum(n_.closest, closest),
            n_.moving + i(jnp.max(jnp.abs(applied)) > 1e-3),
            n_.latched + i(out.latched & ~stall),
            n_.resumed + i((out.resume == hardware.RESUME.index("accepted")) & ~stall),
            n_.detected + i(detected & ~stall),
            n_.unexplained + i(detected & ~stall & ~recent),
        )
        # The robot moves, and the operator reacts to a stop.
        drive = jnp.where(active("ignore"), 0, applied)
        q = c.q + drive[:nj] * ts
        qb = c.qb + plants.base_twist_world(c.qb, drive[nj:]) * ts
        latched = out.latched & ~stall
        phase, timer = c.phase, c.timer + ts
        nxt = jnp.select(
            [(phase == 0) & latched, (phase == 1) & (timer >= REACT),
             (phase == 2) & (timer >= LET_GO) & ~latched, (phase == 2) & (timer >= LET_GO),
             (phase == 3) & (timer >= GRIP)],
            [1, 2, 3, 2, 0],
            phase,
        )  # fmt: skip
        timer = jnp.where(nxt != phase, 0, timer)
        # At LET_GO with the stop still latched, the operator tries resume again (the
        # hand stays off: the let-go ramp is over).
        timer = jnp.where((phase == 2) & (nxt == 2) & (c.timer + ts >= LET_GO), 0.05, timer)
        return _Carry(
            c.k + 1, s1, f1, q, qb, cmd, applied,
            jnp.where(stall, c.k_sent, c.k), (q_in, h_in), jnp.where(delivered, t, c.t_meas),
            nxt, timer, p, R, counts,
        ), (dict(speed=speed_ratio, acc=acc_ratio, faults=out.faults, watchdog=watchdog,
                 latched=out.latched, recent=recent, stall=stall, q=c.q, cmd=cmd, tare=out.tare,
                 held=out.held, kinds=on * (sched.kind + 1), h=h_in, phase=c.phase, grip=grip) if trace else None)  # fmt: skip

    def run(key, q0=None, qb0=None):
        k_sc, k_f, k_n = jax.random.split(key, 3)
        dtype = jnp.asarray(params.dls.eps).dtype
        q0 = jnp.asarray(robot.q_home if q0 is None else q0, dtype)
        qb0 = jnp.zeros(3, dtype) if qb0 is None else jnp.asarray(qb0, dtype)
        p0, tool0 = kinematics.tcp_pose_world(robot, q0, qb0)
        sc = operators.random_scenario(k_sc, n, ts, p0)
        sc = jax.tree.map(lambda x: jnp.asarray(x, dtype), sc)
        per_step = sc._replace(hand=jax.tree.map(lambda g: jnp.broadcast_to(g, (n,)), sc.hand))
        sched = schedule(k_f, seconds, events)
        sched = sched._replace(t0=sched.t0.astype(dtype), t1=sched.t1.astype(dtype))
        R_ref = kinematics.tcp_pose(robot, q0)[1]
        z, zi = jnp.zeros((), dtype), jnp.zeros((), jnp.int32)
        counts = Counts(*([zi] * 6), z, z, jnp.asarray(jnp.inf, dtype), *([zi] * 5))
        carry = _Carry(
            zi, controller.initial_state(R_ref, config, dtype),
            hardware.initial_state(q0, nj, dtype), q0, qb0,
            jnp.zeros(nj + 3, dtype), jnp.zeros(nj + 3, dtype), zi,
            (q0, jnp.asarray(BIAS, dtype)), -ts * jnp.ones((), dtype), zi, z, p0, tool0, counts,
        )  # fmt: skip
        body = lambda c, x: tick(tool0, sched, k_n, c, x)
        last, ys = jax.lax.scan(body, carry, per_step)
        return (last.counts, ys) if trace else last.counts

    return run


def _clip_norm(x, most):
    norm = spatial.safe_norm(x)
    return x * jnp.minimum(1, most / jnp.maximum(norm, most))


def _inputs(q, h, qb, dtype):
    """The controller's inputs of one measurement (no reference twists)."""
    z = jnp.zeros(6, dtype)
    return ControllerInputs(q.astype(dtype), h.astype(dtype), z, z, qb.astype(dtype))


def sweep(robot, params, config, sp, operators_, seconds, seed=0, events=12, **kw):
    """``Counts`` summed (maxima and minima taken) over ``operators_`` random operators."""
    run = make_sweep(robot, params, config, sp, seconds, config.ts, events, **kw)
    keys = jax.random.split(jax.random.key(seed), operators_)
    c = jax.jit(jax.vmap(run))(keys)
    out = {f: int(np.sum(getattr(c, f))) for f in Counts._fields}
    out["worst_acceleration"] = float(np.max(c.worst_acceleration))
    out["worst_speed"] = float(np.max(c.worst_speed))
    out["closest"] = float(np.min(c.closest))
    return out
