"""The hardware path's tick (``docs/safety.md``): the measurement judged and
conditioned (:mod:`jaxcollab.sensing`), the controller's step, the commands limited
(:func:`jaxcollab.safety.limit_commands`), and a protective stop latched until a
deliberate reset. Pure: ``step(..., state, inputs) -> (state, outputs)``; compiled for
the robot by :class:`jaxcollab.realtime.compiled_step.CompiledStep`, scanned over a
simulated robot by :mod:`jaxcollab.sim.faults`.

Any fault (the loop's watchdog, an implausible measurement, the step refusing its
inputs) holds the target at zero, so the rate limiter brings the commands to zero at
the acceleration bound (IEC 60204-1's category-2 stop). The stop is latched: with
``manual_reset`` (the default, for hand guiding: ISO 13849-1's manual reset) the
commands stay at zero until the fault has been clear for ``clear_time``, the hand is
off the tool and then a ``resume`` arrives; without it, once the fault has been clear
for ``clear_time``. Either way they then ramp back within the bound.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxcollab import controller, geometry, kinematics, safety, sensing
from jaxcollab.types import ControllerInputs

#: The loop's watchdog codes, as ``HardwareInputs.fault`` takes them. ``stall``: the
#: loop sent nothing for longer than the robot's command timeout, so the robot has
#: stopped by itself and the commands restart from zero; ``clock``: the robot's stamp
#: is ahead of the clock map (``docs/protocol.md``).
WATCHDOG = ("none", "stale", "nonfinite", "overrun", "not_ok", "restart", "stop", "stall", "clock")
STALL = WATCHDOG.index("stall")

#: What a ``resume`` did, as :attr:`HardwareOutputs.resume`.
RESUME = ("none", "accepted", "refused_fault", "refused_hand", "refused_tare", "not_stopped")


class HardwareInputs(NamedTuple):
    """One tick's measurement and the loop's view of it."""

    controller: ControllerInputs  # q, raw wrench, references, base pose
    fault: jax.Array  # () the loop's watchdog code (WATCHDOG), 0 if none
    dt: jax.Array  # () robot time between this measurement and the one before [s]
    resume: jax.Array  # () nonzero at the tick a resume message arrived


class SafetyState(NamedTuple):
    """What the hardware layer carries between ticks."""

    sensor: sensing.SensorState
    cmd: jax.Array  # (nj + 3,) the last command out: qdot, then (vx, vy, wz)
    clear: jax.Array  # () int32 ticks since the last fault (saturates)
    latched: jax.Array  # () int32 1 while a protective stop waits for its reset


class HardwareOutputs(NamedTuple):
    qdot: jax.Array  # (nj,) joint rates to send [rad/s]
    xdot_base: jax.Array  # (3,) base twist (vx, vy, wz) in B to send
    a: jax.Array  # (6,) the controller's selection (Eq. 6)
    ok: jax.Array  # () bool: the controller accepted its inputs
    held: jax.Array  # () bool: the target is zero (fault, stop latched, tare)
    faults: jax.Array  # () int32 bits of sensing.CHECKS
    tare: jax.Array  # () int32 index into sensing.TARE
    latched: jax.Array  # () bool: a protective stop waits for its reset
    resume: jax.Array  # () int32 index into RESUME


def initial_state(q0, nj: int, dtype=float) -> SafetyState:
    """At start: a tare due, commands zero, not latched; the measurement side at ``q0``."""
    s = sensing.initial_state(nj, dtype)
    q0 = jnp.asarray(q0, dtype)
    s = s._replace(q_prev=q0, q_last=q0)
    return SafetyState(
        s, jnp.zeros(nj + 3, dtype), jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32)
    )


def restarted(f: SafetyState, q0) -> SafetyState:
    """After the robot restarted (a new epoch) at joints ``q0``: the command kept (it
    ramps down from where it was), a re-tare due, the checks afresh, and, once a tare
    had been accepted (the session was running), a protective stop latched."""
    s = sensing.restarted(f.sensor)
    q0 = jnp.asarray(q0, s.q_prev.dtype)
    s = s._replace(q_prev=q0, q_last=q0)
    return f._replace(sensor=s, clear=jnp.zeros_like(f.clear), latched=f.latched | s.has_bias)


def reset_allowed(sp, settled, taring, resumed):
    """Whether a latched stop resets now: the fault clear for clear_time, the tare done,
    and with ``manual_reset`` a resume accepted (the hand was off the tool)."""
    return settled & ~taring & jnp.where(sp.manual_reset > 0, resumed, True)


def _ticks(t, ts):
    return jnp.ceil(t / ts - 1e-6).astype(jnp.int32)


def step(
    robot,
    params,
    sp: safety.SafetyParams,
    config,
    s,
    f: SafetyState,
    inputs: HardwareInputs,
    control=controller.step,
):
    """One tick: ``(controller state, SafetyState, HardwareOutputs)``.

    The controller (``control``, :func:`jaxcollab.step` unless another with its
    signature is given) sees the checked joints and the conditioned wrench; on a fault
    its state is kept as it was. ``config.object_limits`` decides the object bound here
    as in the step; the joint bound is always on.
    """
    ts, nj = config.ts, robot.nj
    x = inputs.controller
    watchdog = inputs.fault.astype(jnp.int32)
    cmd_prev = jnp.where(watchdog == STALL, 0, f.cmd)  # the robot has stopped by itself
    sensor, m = sensing.sense(
        sp, f.sensor, robot.qdot_max, x.q, x.h_ext, cmd_prev[:nj], inputs.dt, ts
    )
    refs_ok = jnp.all(jnp.isfinite(x.xdot_ref_tool)) & jnp.all(jnp.isfinite(x.xdot_ref_base))
    q_base = jnp.where(jnp.all(jnp.isfinite(x.q_base)), x.q_base, 0)
    x = x._replace(q=m.q, h_ext=m.h_ext, q_base=q_base)
    s_new, out = control(robot, params, s, x, config)
    fault = (watchdog != 0) | (m.faults != 0) | ~out.ok | ~refs_ok
    s_new = jax.tree.map(lambda a, b: jnp.where(fault, b, a), s_new, s)
    clear = jnp.where(fault, 0, jnp.minimum(f.clear + 1, 2**30))
    settled = clear >= _ticks(sp.clear_time, ts)
    taring = sensor.taring > 0
    latched = (f.latched > 0) | fault
    asked = inputs.resume != 0
    resume = jnp.select(
        [~asked, ~latched, ~settled, taring, ~m.released],
        [
            RESUME.index(k)
            for k in ("none", "not_stopped", "refused_fault", "refused_tare", "refused_hand")
        ],
        RESUME.index("accepted"),
    ).astype(jnp.int32)
    reset = reset_allowed(sp, settled, taring, resume == RESUME.index("accepted"))
    latched = latched & ~reset
    held = latched | taring
    objects = None
    if config.object_limits:
        p_world_base, R_world_base = kinematics.base_pose(robot, q_base)
        objs = geometry.to_base(robot.objects, R_world_base, p_world_base)
        p_tcp = kinematics.tcp_pose(robot, m.q)[0]
        radius, d_min = safety.tcp_sphere(params)
        objects = (geometry.contacts(objs, p_tcp, radius), d_min, config.object_decel)
    cmd = safety.limit_commands(
        robot,
        sp,
        cmd_prev,
        m.q,
        out.qdot,
        out.xdot_base,
        held,
        ts,
        config.joint_limit_decel,
        objects,
    )
    f = SafetyState(sensor, cmd, clear, latched.astype(jnp.int32))
    outputs = HardwareOutputs(
        cmd[:nj], cmd[nj:], out.a, out.ok, held, m.faults, m.tare, latched, resume
    )
    return s_new, f, outputs
