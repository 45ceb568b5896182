"""The safety layer: limits every command obeys, whatever the controller asks.

Two parts (``docs/safety.md`` gives each default and the standard behind it):

- :func:`scale_to_joint_limits`, inside :func:`jaxcollab.step` by default
  (``ControllerConfig.joint_limits``): a joint never moves past its position limit.
  Pure, differentiable (no NaN gradient at a limit), stateless.
- The hardware layer, straight after the step on the hardware path
  (:class:`jaxcollab.realtime.compiled_step.CompiledStep`; an option elsewhere):
  :func:`condition_wrench` (tare at start, low-pass filter, deadband) before the step
  and :func:`limit_commands` (TCP speed cap, velocity limits, acceleration limits,
  category-2 stop on every fault, hold until the fault has been clear a while, ramp
  back) after it. Its numbers are :class:`SafetyParams`; what it carries between
  ticks is :class:`SafetyState`.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollab import redundancy, spatial
from jaxcollab.robot import Robot


class InvalidSafetyParams(ValueError):
    """Safety parameters outside their ranges."""


class SafetyParams(NamedTuple):
    """The hardware layer's limits (a pytree of arrays; make it with :meth:`create`)."""

    qddot_max: jax.Array  # () or (nj,) joint acceleration and stop deceleration [rad/s^2]
    base_acc_max: jax.Array  # (3,) base (vx, vy, wz) acceleration [m/s^2, m/s^2, rad/s^2]
    v_tcp_max: jax.Array  # () TCP linear speed cap [m/s] (ISO 10218-1 reduced speed)
    w_tcp_max: jax.Array  # () TCP angular speed cap [rad/s]
    force_deadband: jax.Array  # () |f| below this is no push [N]
    torque_deadband: jax.Array  # () |tau| below this is no twist [N m]
    wrench_cutoff: jax.Array  # () first-order low-pass cutoff on the wrench [Hz]
    tare_time: jax.Array  # () wrench bias averaged over this long at start; robot held [s]
    clear_time: jax.Array  # () a fault must be clear this long before commands resume [s]

    @classmethod
    def create(cls, dtype=float, **overrides) -> "SafetyParams":
        """The defaults of ``docs/safety.md``, with ``overrides``; validated."""
        values = dict(DEFAULTS) | overrides
        unknown = set(values) - set(cls._fields)
        if unknown:
            raise InvalidSafetyParams(
                f"unknown safety parameters {sorted(unknown)}; expected {cls._fields}"
            )
        p = cls(**{k: jnp.asarray(values[k], dtype) for k in cls._fields})
        validate(p)
        return p


DEFAULTS = dict(
    qddot_max=10.0,
    base_acc_max=(1.0, 1.0, 2.0),
    v_tcp_max=0.25,
    w_tcp_max=1.0,
    force_deadband=1.0,
    torque_deadband=0.1,
    wrench_cutoff=30.0,
    tare_time=0.2,
    clear_time=0.05,
)


def validate(p: SafetyParams, robot: Robot | None = None, joint_limit_decel=None):
    """Raise :class:`InvalidSafetyParams` naming every value out of range (host side).

    With ``robot``, ``qddot_max`` must broadcast to its joints; with
    ``joint_limit_decel`` (``ControllerConfig``), it must not exceed ``qddot_max``
    (else the acceleration limit could not follow the joint-limit braking curve).
    """
    v = {k: np.asarray(x, float) for k, x in p._asdict().items()}
    bad = [f"{k} must be finite, got {x}" for k, x in v.items() if not np.all(np.isfinite(x))]
    positive = ("qddot_max", "base_acc_max", "v_tcp_max", "w_tcp_max", "wrench_cutoff")
    bad += [f"{k} must be > 0, got {v[k]}" for k in positive if not np.all(v[k] > 0)]
    nonneg = ("force_deadband", "torque_deadband", "tare_time", "clear_time")
    bad += [f"{k} must be >= 0, got {v[k]}" for k in nonneg if not np.all(v[k] >= 0)]
    if v["base_acc_max"].shape != (3,):
        bad.append(f"base_acc_max must have shape (3,), got {v['base_acc_max'].shape}")
    shapes = {k: x.shape for k, x in v.items() if k not in ("qddot_max", "base_acc_max")}
    bad += [f"{k} must be a scalar, got shape {s}" for k, s in shapes.items() if s != ()]
    nj = None if robot is None else robot.nj
    if v["qddot_max"].shape not in ((), (nj,)):
        bad.append(f"qddot_max must be a scalar or ({nj},), got shape {v['qddot_max'].shape}")
    elif joint_limit_decel is not None and np.any(v["qddot_max"] < joint_limit_decel):
        bad.append(
            f"qddot_max {v['qddot_max']} must be >= ControllerConfig.joint_limit_decel "
            f"{joint_limit_decel}"
        )
    if bad:
        raise InvalidSafetyParams("; ".join(bad))


# -- joint position limits (inside jc.step) ------------------------------------------


def approach_bound(gap, decel, ts):
    """The speed at which a gap to a limit ([m] or [rad]) can still close to 0 braking at
    ``decel``, and one sample at which does not overshoot: ``max(0, min(sqrt(2 a g),
    g / Ts))``; 0 where the gap is closed, finite gradients at ``g = 0``."""
    tiny = jnp.finfo(jnp.result_type(gap, float)).tiny ** 0.5
    brake = jnp.sqrt(2 * decel * jnp.maximum(gap, tiny))
    return jnp.maximum(jnp.minimum(brake, gap / ts), 0)


def joint_velocity_bounds(q, q_lo, q_hi, limited, decel, ts):
    r"""Per-joint velocity bounds that keep ``q`` inside ``[q_lo, q_hi]``.

    .. math:: \dot q_i \le \max(0, \min(\sqrt{2 a (q^+_i - q_i)}, (q^+_i - q_i)/T_s))

    and the mirror bound below: the braking curve of deceleration ``a = decel``, and
    the one-sample bound (one sample at that speed lands on the limit). Past a limit
    the bound is 0 outward (the joint may only come back). Unlimited joints get
    ``±inf``. The square root is taken of at least a tiny distance, so its gradient
    stays finite at the limit (where the one-sample bound is the smaller anyway).
    """
    free = limited == 0
    return (
        jnp.where(free, -jnp.inf, -approach_bound(q - q_lo, decel, ts)),
        jnp.where(free, jnp.inf, approach_bound(q_hi - q, decel, ts)),
    )


def scale_to_joint_limits(robot: Robot, q, qdot, decel, ts):
    """``qdot`` scaled uniformly (direction kept) into :func:`joint_velocity_bounds`;
    ``(qdot, scale)`` with ``scale`` in [0, 1].

    Uniform, as the paper's velocity limits: the arm keeps the twist the constraints
    chose (a per-joint clip would turn it, into a locked axis too), and slows as a
    whole near a limit; at a limit it moves only where that joint comes back. Each
    ratio ``bound_i / qdot_i`` is formed only where ``qdot_i`` passes its bound (so
    ``qdot_i`` is nonzero there): no division by zero in values or gradients.
    """
    lo, hi = joint_velocity_bounds(q, robot.q_lo, robot.q_hi, robot.limited, decel, ts)
    up, down = qdot > hi, qdot < lo
    ratio = jnp.where(
        up,
        hi / jnp.where(up, qdot, 1),
        jnp.where(down, lo / jnp.where(down, qdot, 1), 1),
    )
    scale = jnp.minimum(jnp.min(ratio, initial=1), 1)
    return qdot * scale, scale


def scale_to_objects(J, qdot, contacts, d_min, decel, ts):
    """``qdot`` scaled uniformly so the TCP sphere approaches no object faster than
    :func:`approach_bound` of its gap to ``d_min``; ``(qdot, scale)``, scale in [0, 1].

    The paper's distance constraint (Alg. 1, Eq. 16) gives the base an axis as the
    sphere nears an object, but the arm's damped least squares does not track its
    share exactly, so the sphere can still drift past ``d_min`` (4 in 1,000 random
    60 s operators, up to 7 mm into the base body: docs/safety.md). This bound acts
    on the arm's own motion relative to B, which is all of it for objects attached to
    the base; the base's motion toward world objects is not bounded here.
    """
    v = J[:3] @ qdot  # the arm's TCP velocity in B [m/s]
    approach = contacts.normal @ v  # (n,) toward each object (normal: into it)
    allowed = approach_bound(contacts.distance - d_min, decel, ts)
    over = approach > allowed
    ratio = jnp.where(over, allowed / jnp.where(over, approach, 1), 1)
    scale = jnp.minimum(jnp.min(ratio, initial=1), 1)
    return qdot * scale, scale


def tcp_twist(J, p_base_tcp, qdot, xdot_base):
    """The TCP twist in B (v, w) that arm rates ``qdot`` and base twist (vx, vy, wz)
    produce together (docs/method.md §3: the base's twist moved to the TCP)."""
    vx, vy, wz = xdot_base[0], xdot_base[1], xdot_base[2]
    z = jnp.zeros((), qdot.dtype)
    v_base = jnp.stack([vx - wz * p_base_tcp[1], vy + wz * p_base_tcp[0], z])
    return J @ qdot + jnp.concatenate([v_base, jnp.stack([z, z, wz])])


# -- the hardware layer ----------------------------------------------------------------


class SafetyState(NamedTuple):
    """What the hardware layer carries between ticks."""

    h_filt: jax.Array  # (6,) low-passed, tared wrench [N, N m]
    h_bias: jax.Array  # (6,) sensor bias from the tare [N, N m]
    n_tare: jax.Array  # () int32 samples averaged into h_bias so far
    clear: jax.Array  # () int32 ticks since the last fault (saturates)
    cmd: jax.Array  # (nj + 3,) the last command out: qdot, then (vx, vy, wz)


def initial_state(nj: int, dtype=float) -> SafetyState:
    """At start: no wrench, no bias yet, not clear (held), commands zero."""
    z = lambda n: jnp.zeros(n, dtype)
    i = lambda: jnp.zeros((), jnp.int32)
    return SafetyState(z(6), z(6), i(), i(), z(nj + 3))


def _ticks(t, ts):
    return jnp.ceil(t / ts - 1e-6).astype(jnp.int32)


def condition_wrench(p: SafetyParams, s: SafetyState, h_raw, ts):
    """Tare, low-pass and deadband the measured wrench; ``(state, wrench for the step)``.

    During the tare (the first ``tare_time``) the bias is the running mean and the
    step sees zero. Afterwards: ``h_filt += alpha (h_raw - bias - h_filt)`` with
    ``alpha = 1 - exp(-2 pi f_c Ts)``, then each of force and torque shrunk by its
    deadband along its own direction (continuous). A non-finite ``h_raw`` leaves the
    state as it was and is passed on as is (the step refuses it: ``ok = 0``).
    """
    finite = jnp.all(jnp.isfinite(h_raw))
    h = jnp.where(finite, h_raw, 0)
    taring = s.n_tare < _ticks(p.tare_time, ts)
    n = s.n_tare.astype(h.dtype)
    bias = jnp.where(taring, s.h_bias + (h - s.h_bias) / (n + 1), s.h_bias)
    alpha = 1 - jnp.exp(-2 * jnp.pi * p.wrench_cutoff * ts)
    h_filt = jnp.where(taring, 0, s.h_filt + alpha * (h - bias - s.h_filt))

    def shrink(x, band):
        norm = spatial.safe_norm(x)
        return x * (jnp.maximum(norm - band, 0) / jnp.maximum(norm, band + jnp.finfo(x.dtype).tiny))

    out = jnp.concatenate(
        [shrink(h_filt[:3], p.force_deadband), shrink(h_filt[3:], p.torque_deadband)]
    )
    new = s._replace(h_filt=h_filt, h_bias=bias, n_tare=s.n_tare + taring.astype(jnp.int32))
    new = jax.tree.map(lambda a, b: jnp.where(finite, a, b), new, s)
    return new, jnp.where(finite, out, h_raw)


def limit_commands(
    robot: Robot, p: SafetyParams, s: SafetyState, q, qdot, xdot_base, twist, fault, ts, decel
):
    """The commands to send this tick; ``(state, qdot, xdot_base, held)``.

    In order: hold (target zero) while ``fault``, during the tare, and until the fault
    has been clear for ``clear_time``; scale uniformly to the TCP speed caps (``twist``:
    the TCP twist in B the requested commands give, :func:`tcp_twist`) and to the
    joint and base velocity limits; move from the last command toward the target by at
    most ``qddot_max Ts`` per joint and ``base_acc_max Ts`` per base axis (one scale for
    all, so the direction is kept; this is the category-2 stop and the ramp back);
    last, the joint position limits (:func:`scale_to_joint_limits` on the arm, braking
    at ``decel`` <= ``qddot_max``, so the two agree away from the one-sample bound).
    """
    nj = robot.nj
    held = fault | (s.clear < _ticks(p.clear_time, ts)) | (s.n_tare < _ticks(p.tare_time, ts))
    tcp = jnp.minimum(
        p.v_tcp_max / jnp.maximum(spatial.safe_norm(twist[:3]), p.v_tcp_max),
        p.w_tcp_max / jnp.maximum(spatial.safe_norm(twist[3:]), p.w_tcp_max),
    )
    qdot, _ = redundancy.scale_to_limits(qdot * tcp, robot.qdot_max)
    xdot_base, _ = redundancy.scale_base_to_limits(xdot_base * tcp, robot.base_vel_max)
    target = jnp.where(held, 0, jnp.concatenate([qdot, xdot_base]))
    target = jnp.where(jnp.isfinite(target), target, 0)
    step_max = jnp.concatenate([jnp.broadcast_to(p.qddot_max, (nj,)), p.base_acc_max]) * ts
    delta = target - s.cmd
    cmd = s.cmd + delta / jnp.maximum(1, jnp.max(jnp.abs(delta) / step_max))
    q_ok = jnp.all(jnp.isfinite(q))
    scaled, _ = scale_to_joint_limits(robot, jnp.where(q_ok, q, robot.q_home), cmd[:nj], decel, ts)
    cmd = cmd.at[:nj].set(jnp.where(q_ok, scaled, cmd[:nj]))
    clear = jnp.where(fault, 0, jnp.minimum(s.clear + 1, 2**30))
    return s._replace(clear=clear, cmd=cmd), cmd[:nj], cmd[nj:], held
