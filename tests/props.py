"""Property checks of the safety layer, shared by its tests and by tests/test_mutations.py
(which removes one safety at a time and asserts that the check then fails). Each
builds and jits its own functions, so a stage monkeypatched before the call is traced.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollab import geometry, hardware, kinematics, safety, sensing
from jaxcollab.types import ControllerInputs

from helpers import DTYPE

TS = 1e-3


def commands_property(robot, sp, n_cases=32, ticks=600, seed=0):
    """Random cases through :func:`jaxcollab.safety.limit_commands` on a kinematic plant:
    joints started near their limits and driven toward them, the requested commands a
    random walk with jumps up to 10x the velocity limits, the hold switched on and off
    at random. Returns the counts of ticks (over all cases) where what is sent breaks
    the acceleration bound, a velocity limit, a speed cap (at the true joints) or a
    joint limit, and how often each bound was reached (so a pass means something). The
    object bound: tests/test_safety.py and the random-fault sweep."""
    nj = robot.nj
    lo, hi = np.asarray(robot.q_lo), np.asarray(robot.q_hi)
    vmax = np.r_[np.asarray(robot.qdot_max), np.asarray(robot.base_vel_max)]
    step = np.asarray(safety.step_max(robot, sp, TS))
    decel = 5.0

    def tick(c, x):
        cmd, q = c
        want, held = x
        pts = safety.point_jacobians(robot, sp, q)
        new = safety.limit_commands(robot, sp, cmd, q, want[:nj], want[nj:], held, TS, decel)
        v, w = safety.point_speeds(pts, new)
        speed = jnp.max(jnp.r_[v / pts.cap, (w / pts.w_cap)[None]])
        q1 = q + new[:nj] * TS
        out = dict(
            acceleration=jnp.max(jnp.abs(new - cmd) / step),
            velocity=jnp.max(jnp.abs(new) / vmax),
            speed=speed,
            position=jnp.max(jnp.maximum(q1 - hi, lo - q1)),
        )
        return (new, q1), out

    rng = np.random.default_rng(seed)
    # A few joints start 0.05-0.3 rad from a limit and are asked toward it, at random
    # fractions of their velocity limits, the others anywhere; the request changes every
    # ~150 ticks and the hold comes and goes, so the rate limiter has far to go while
    # joints near their limits must still brake in time.
    side = np.where(rng.uniform(size=(n_cases, nj)) < 0.5, -1.0, 1.0)
    near = rng.uniform(size=(n_cases, nj)) < 0.4
    gap = rng.uniform(0.05, 0.3, (n_cases, nj))
    q0 = np.clip(
        np.asarray(robot.q_home) + rng.uniform(-0.5, 0.5, (n_cases, nj)), lo + 0.3, hi - 0.3
    )
    q0 = np.where(near, np.where(side > 0, hi - gap, lo + gap), q0)
    switch = np.cumsum(rng.uniform(size=(n_cases, ticks)) < 1 / 150, axis=1)
    dirs = rng.uniform(-1, 1, (n_cases, ticks + 1, nj + 3))
    dirs[..., :nj] = np.where(near[:, None], side[:, None] * np.abs(dirs[..., :nj]), dirs[..., :nj])
    want = np.take_along_axis(dirs, switch[..., None], axis=1) * vmax * 1.5
    starts = rng.uniform(size=(n_cases, ticks)) < 1 / 150
    held = np.array([np.convolve(h, np.ones(60))[:ticks] > 0 for h in starts])

    @jax.jit
    def run(q0, want, held):
        z = jnp.zeros(nj + 3, DTYPE)
        return jax.vmap(lambda q, w, h: jax.lax.scan(tick, (z, q), (w, h))[1])(q0, want, held)

    cast = lambda a: jnp.asarray(a, DTYPE)
    out = {k: np.asarray(v) for k, v in run(cast(q0), cast(want), jnp.asarray(held)).items()}
    tol = 1e-9 if DTYPE == jnp.float64 else 2e-5
    return {
        "acceleration": int(np.sum(out["acceleration"] > 1 + tol)),
        "velocity": int(np.sum(out["velocity"] > 1 + tol)),
        "speed": int(np.sum(out["speed"] > 1 + tol)),
        "position": int(np.sum(out["position"] > tol)),
        "at_acceleration": int(np.sum(out["acceleration"] > 1 - 1e-6)),
        "at_speed": int(np.sum(out["speed"] > 1 - safety.CAP_MARGIN - 1e-3)),  # aimed below
        "near_limit": int(np.sum(out["position"] > -1e-3)),
        "worst": {k: float(np.max(v)) for k, v in out.items()},
    }


class Out(NamedTuple):
    qdot: jax.Array
    xdot_base: jax.Array
    a: jax.Array
    ok: jax.Array


def admittance(robot, params, s, x, config):
    """A cheap stand-in for :func:`jaxcollab.step` (same signature): joint rates from
    the wrench through J^T, the base from the planar force; for the layer's tests."""
    J = kinematics.tcp_jacobian(robot, x.q)
    qdot = J.T @ (x.h_ext / jnp.asarray([20.0, 20, 20, 2, 2, 2], x.q.dtype))
    xb = jnp.stack([x.h_ext[0], x.h_ext[1], x.h_ext[5]]) / 50
    ok = jnp.all(jnp.isfinite(x.q)) & jnp.all(jnp.isfinite(x.h_ext))
    return s, Out(jnp.where(ok, qdot, 0), jnp.where(ok, xb, 0), jnp.ones(6, qdot.dtype), ok)


def layer_run(robot, params, config, sp, h, q=None, fault=None, resume=None, dt=TS):
    """:func:`jaxcollab.hardware.step` with :func:`admittance` for the controller, on a
    kinematic plant, over the wrenches ``h`` (n, 6) (and per-tick ``q`` overrides where
    not NaN, ``fault`` codes, ``resume`` flags). Returns per-tick outputs and q."""
    n = h.shape[0]
    nj = robot.nj
    q_in = np.full((n, nj), np.nan) if q is None else q
    fault = np.zeros(n) if fault is None else fault
    resume = np.zeros(n) if resume is None else resume

    @jax.jit
    def run(h, q_in, fault, resume):
        q0 = jnp.asarray(robot.q_home, DTYPE)

        def tick(c, x):
            f, q = c
            h, q_over, code, res = x
            q_meas = jnp.where(jnp.isnan(q_over), q, q_over)
            z = jnp.zeros(6, DTYPE)
            inputs = hardware.HardwareInputs(
                ControllerInputs(q_meas, h, z, z, jnp.zeros(3, DTYPE)),
                code,
                jnp.asarray(dt, DTYPE),
                res,
            )
            _, f, o = hardware.step(robot, params, sp, config, None, f, inputs, admittance)
            return (f, q + o.qdot * TS), (o, q)

        f0 = hardware.initial_state(q0, nj, DTYPE)
        xs = tuple(jnp.asarray(a, DTYPE) for a in (h, q_in, fault, resume))
        return jax.lax.scan(tick, (f0, q0), xs)[1]

    o, qs = run(h, q_in, fault, resume)
    return jax.tree.map(np.asarray, o), np.asarray(qs)


def sensor_run(sp, robot, h, q, cmd=None, dt=TS):
    """:func:`jaxcollab.sensing.sense` over wrenches ``h`` (n, 6) and joints ``q``
    (n, nj) with the arm's commands ``cmd`` (n, nj); per-tick ``Sensed``."""
    n, nj = q.shape
    cmd = np.zeros((n, nj)) if cmd is None else cmd
    dts = np.broadcast_to(np.asarray(dt, float), (n,))

    @jax.jit
    def run(h, q, cmd, dts):
        s0 = sensing.initial_state(nj, DTYPE)._replace(q_prev=q[0], q_last=q[0])

        def tick(s, x):
            return sensing.sense(sp, s, robot.qdot_max, *x, TS)

        return jax.lax.scan(tick, s0, (q, h, cmd, dts))[1]

    with np.errstate(over="ignore"):  # 1e100 is inf in float32, as the compiled step casts
        args = [jnp.asarray(np.asarray(a, DTYPE)) for a in (h, q, cmd, dts)]
    return jax.tree.map(np.asarray, run(*args))


def sensor_case(robot, kind, n=400, at=250, seed=0):
    """A still robot with a noisy, biased sensor and, from tick ``at``, one fault of
    ``kind``; ``(h, q, cmd)`` for :func:`sensor_run`."""
    rng = np.random.default_rng(seed)
    nj = robot.nj
    h = np.asarray([0.8, -0.5, 1.2, 0.02, -0.03, 0.01]) + rng.normal(0, 0.05, (n, 6)) * [
        1,
        1,
        1,
        0.04,
        0.04,
        0.04,
    ]
    q = np.tile(np.asarray(robot.q_home, float), (n, 1)) + rng.normal(0, 1e-6, (n, nj))
    cmd = np.zeros((n, nj))
    if kind in ("q_stuck", "not_following", "moving"):
        cmd[at - 100 :, 2] = 0.4  # joint 3 commanded to move
        q[:, 2] += np.cumsum(np.r_[0, cmd[:-1, 2]]) * TS  # and it does, until the fault
    if kind == "spike":
        h[at, :3] = 1e100
    elif kind == "saturate":
        h[at:, 0] = 250.0
    elif kind == "wrench_jump":
        h[at:, :3] += 60.0  # in one sample
    elif kind == "q_jump":
        q[at, 0] += 1.0
    elif kind == "q_stuck":
        q[at:, 2] = q[at, 2]
    elif kind == "not_following":
        q[at:, 2] = q[at, 2] + np.cumsum(cmd[at:, 2]) * TS * 0.3  # at 30 % of the command
    elif kind == "wrench_stuck":
        h[at:] = h[at]
    elif kind == "nonfinite":
        h[at, 4] = np.nan
    return h, q, cmd


def sensor_detects(robot, sp, kind, **kw):
    """The ticks at which the check of ``kind`` fires, on :func:`sensor_case`."""
    h, q, cmd = sensor_case(robot, kind, **kw)
    out = sensor_run(sp, robot, h, q, cmd)
    check = {"spike": "wrench_range", "saturate": "wrench_range", "wrench_jump": "wrench_rate"}
    check |= {"q_jump": "q_rate", "moving": None}
    bit = sum(sensing.BIT.values()) if kind == "moving" else sensing.BIT[check.get(kind, kind)]
    if kind == "spike" and DTYPE != jnp.float64:
        bit |= sensing.BIT["nonfinite"]  # 1e100 N is an infinity in float32
    return np.flatnonzero(out.faults & bit), out


def tare_case(robot, push, n=1500, release=800, seed=1, ramp=False):
    """A hand pressing ``push`` N on the tool from the start until ``release`` (a ramp
    from zero if ``ramp``), then off; the sensor's bias and noise as above."""
    rng = np.random.default_rng(seed)
    bias = np.asarray([0.8, -0.5, 1.2, 0.02, -0.03, 0.01])
    h = bias + rng.normal(0, 0.05, (n, 6)) * [1, 1, 1, 0.04, 0.04, 0.04]
    hand = np.where(np.arange(n) < release, push, 0.0)
    if ramp:
        hand = hand * np.clip(np.arange(n) / release, 0, 1)
    h[:, 0] += hand
    q = np.tile(np.asarray(robot.q_home, float), (n, 1))
    return h, q, bias


def objects_property(robot, sp, ticks=1500, d_min=0.001, radius=0.15):
    """The arm pushed at full speed toward the base's own body (the TCP's Jacobian
    pseudo-inverse of a twist toward it), the hold on and off, through
    :func:`jaxcollab.safety.limit_commands` with the object bound: the smallest
    distance minus ``d_min`` [m] and the largest acceleration ratio."""
    nj = robot.nj
    decel = 5.0
    step = np.asarray(safety.step_max(robot, sp, TS))

    def tick(c, held):
        cmd, q = c
        J = kinematics.tcp_jacobian(robot, q)
        want = jnp.linalg.pinv(J[:3]) @ jnp.asarray([-0.6, 0.0, -0.2], q.dtype)
        contacts = geometry.contacts(robot.objects, kinematics.tcp_pose(robot, q)[0], radius)
        new = safety.limit_commands(
            robot, sp, cmd, q, want, jnp.zeros(3, q.dtype), held, TS, decel,
            (contacts, d_min, 2.0),
        )  # fmt: skip
        out = (jnp.min(contacts.distance) - d_min, jnp.max(jnp.abs(new - cmd) / step))
        return (new, q + new[:nj] * TS), out

    held = (np.arange(ticks) % 400) > 360

    @jax.jit
    def run(held):
        z = jnp.zeros(nj + 3, DTYPE)
        return jax.lax.scan(tick, (z, jnp.asarray(robot.q_home, DTYPE)), held)[1]

    gap, acc = (np.asarray(v) for v in run(jnp.asarray(held)))
    return float(gap.min()), float(acc.max()), float(gap[0])


def received_violations(robot, sp, rec, params=None, d_min=0.001, radius=0.15, q_tol=1e-6):
    """On every command a robot received and applied (``robot-sim --record``; after its
    timeout it applies none until one comes near zero): the largest change from what it
    applied before (its last command, or zero after its timeout) over the
    acceleration bound; the largest speed over its cap at the robot's joints then; the
    largest command over its velocity limit; the farthest a joint was past its limit;
    the smallest distance of the TCP sphere to an object minus d_min."""
    on = np.asarray(rec["applied"])  # the others: held at zero after its timeout
    cmd, q = np.asarray(rec["command"])[on], np.asarray(rec["q"])[on]
    before = np.vstack([np.zeros(cmd.shape[1]), cmd[:-1]])
    before[np.asarray(rec["after_timeout"])[on]] = 0
    step = np.asarray(safety.step_max(robot, sp, TS))
    vmax = np.r_[np.asarray(robot.qdot_max), np.asarray(robot.base_vel_max)]

    @jax.jit
    def at(q, c):
        pts = safety.point_jacobians(robot, sp, q)
        v, w = safety.point_speeds(pts, c)
        contacts = geometry.contacts(robot.objects, kinematics.tcp_pose(robot, q)[0], radius)
        return jnp.max(jnp.r_[v / pts.cap, (w / pts.w_cap)[None]]), jnp.min(contacts.distance)

    speed, dist = (np.asarray(a) for a in jax.vmap(at)(jnp.asarray(q), jnp.asarray(cmd)))
    lo, hi = np.asarray(robot.q_lo), np.asarray(robot.q_hi)
    return {
        "acceleration": float(np.max(np.abs(cmd - before) / step, initial=0)),
        "speed": float(np.max(speed, initial=0)),
        "velocity": float(np.max(np.abs(cmd) / vmax, initial=0)),
        "position": float(np.max(np.maximum(q - hi, lo - q), initial=-np.inf)),
        "gap": float(np.min(dist, initial=np.inf) - d_min),
        "commands": int(cmd.shape[0]),
        "ignored": int(np.sum(~on)),
        "moving": int(np.sum(np.abs(cmd).max(axis=1, initial=0) > 1e-3)),
    }
