"""What the hardware layer makes of the measurements (``docs/safety.md``): the tare,
the wrench's filter and deadband, and the plausibility checks that turn a misbehaving
sensor or robot into a fault (a category-2 stop, :mod:`jaxcollab.hardware`).

Times are the robot's: ``dt`` is the time between the stamps of this measurement and
the one before (0 when the loop reuses a measurement), so the tare's window and the
rates are in seconds of sensor data whatever the loop's own rate.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxcollab import spatial
from jaxcollab.safety import SafetyParams

#: The plausibility checks, as bits of :attr:`Sensed.faults` (bit i: ``CHECKS[i]``).
CHECKS = (
    "nonfinite",  # a NaN or an infinity in q or the wrench
    "wrench_range",  # a component at or beyond the sensor's rated range (saturated)
    "wrench_rate",  # the wrench changed faster than force_rate_max / torque_rate_max
    "wrench_stuck",  # the wrench exactly constant for stuck_time
    "q_rate",  # a joint moved faster than q_speed_factor x its velocity limit
    "q_stuck",  # a joint's q unchanged while commanded to travel stuck_travel
    "not_following",  # measured motion minus commanded motion beyond follow_error_max
)
BIT = {name: 1 << i for i, name in enumerate(CHECKS)}

#: The tare's condition, as :attr:`Sensed.tare`: done, accumulating its window, waiting
#: for the robot to be at rest, or (for the tick it happened) why a window was refused.
TARE = ("done", "taring", "waiting", "refused_spread", "refused_bias", "refused_force")


#: The most of the tare's window one sample stands for [s] (after a stall of the loop,
#: one measurement may come seconds after the one before).
SAMPLE_SPAN = 0.01


class SensorState(NamedTuple):
    """What the measurement side carries between ticks."""

    h_filt: jax.Array  # (6,) low-passed, tared wrench [N, N m]
    h_lp: jax.Array  # (6,) low-passed raw wrench (the tare's spread is taken of it)
    h_bias: jax.Array  # (6,) sensor bias from the last accepted tare
    has_bias: jax.Array  # () int32 1 once a tare was accepted
    taring: jax.Array  # () int32 1 while a tare is due (the layer holds)
    tare_n: jax.Array  # () int32 samples in the current window
    tare_t: jax.Array  # () robot time in the current window [s]
    tare_sum: jax.Array  # (6,) their sum
    tare_lo: jax.Array  # (6,) the smallest low-passed value per component
    tare_hi: jax.Array  # (6,) the largest
    primed: jax.Array  # () int32 1 once a measurement was seen (rates need two)
    q_prev: jax.Array  # (nj,) the last plausible q, advanced by the commands since
    h_prev: jax.Array  # (6,) the last plausible wrench
    q_age: jax.Array  # () robot time since q_prev was measured [s]
    h_age: jax.Array  # () and h_prev
    q_last: jax.Array  # (nj,) the last finite q received
    h_last: jax.Array  # (6,) the last finite wrench received
    stuck: jax.Array  # (nj,) commanded travel since each q last changed [rad]
    same_t: jax.Array  # () robot time the wrench has stayed exactly the same [s]
    follow: jax.Array  # (nj,) leaky sum of measured minus commanded motion [rad]


class Sensed(NamedTuple):
    """What one tick's measurement gives the rest of the tick."""

    q: jax.Array  # (nj,) joints for the controller and the bounds: the measured ones
    # if plausible, else the last plausible ones advanced by the commands sent
    h_ext: jax.Array  # (6,) wrench for the step: tared, filtered, deadbanded (0 taring)
    faults: jax.Array  # () int32 bits of CHECKS
    tare: jax.Array  # () int32 index into TARE
    released: jax.Array  # () bool: the wrench is inside both deadbands (no hand on it)


def initial_state(nj: int, dtype=float) -> SensorState:
    """At start: no bias, a tare due, nothing measured yet."""
    z = lambda *n: jnp.zeros(n, dtype)
    i = lambda v=0: jnp.asarray(v, jnp.int32)
    return SensorState(
        z(6), z(6), z(6), i(), i(1), i(), z(), z(6), z(6), z(6), i(),
        z(nj), z(6), z(), z(), z(nj), z(6), z(nj), z(), z(nj),
    )  # fmt: skip


def restarted(s: SensorState) -> SensorState:
    """After a robot restart: the bias kept, a re-tare due (which accepts no force,
    docs/safety.md), every rate and stuck check started afresh."""
    fresh = initial_state(s.q_prev.shape[0], s.h_filt.dtype)
    return fresh._replace(h_bias=s.h_bias, has_bias=s.has_bias)


def deadband(h, p: SafetyParams):
    """Force and torque each shrunk by their deadband along their own direction."""

    def shrink(x, band):
        norm = spatial.safe_norm(x)
        return x * (jnp.maximum(norm - band, 0) / jnp.maximum(norm, band + jnp.finfo(x.dtype).tiny))

    return jnp.concatenate([shrink(h[:3], p.force_deadband), shrink(h[3:], p.torque_deadband)])


# -- the checks, one each (docs/testing.md removes each in turn) ---------------------------


def wrench_in_range(p: SafetyParams, h):
    """Every component strictly inside the sensor's rated range (at it: saturated)."""
    return jnp.all(jnp.abs(h) < p.wrench_range)


def wrench_rate_ok(p: SafetyParams, h, h_prev, span):
    """The change since the last plausible wrench, ``span`` seconds ago, is physical."""
    rate = jnp.concatenate([jnp.full(3, p.force_rate_max), jnp.full(3, p.torque_rate_max)])
    return jnp.all(jnp.abs(h - h_prev) <= rate * span)


def wrench_stuck(p: SafetyParams, same_t):
    """Exactly the same wrench for ``stuck_time``: no real sensor is that quiet."""
    return same_t >= p.stuck_time


def joint_rate_ok(p: SafetyParams, qdot_max, q, q_est, span):
    """No joint farther from where the commands took it than ``q_speed_factor`` x its
    velocity limit x ``span`` (the time since its last plausible value)."""
    return jnp.all(jnp.abs(q - q_est) <= p.q_speed_factor * qdot_max * span)


def joint_stuck(p: SafetyParams, stuck):
    """A joint commanded to travel ``stuck_travel`` while its q never changed."""
    return jnp.any(stuck > p.stuck_travel)


def following_error(p: SafetyParams, follow, dq, arm, dt):
    """The leaky sum of measured minus commanded motion (time constant ``follow_time``)."""
    return follow * jnp.exp(-dt / p.follow_time) + (dq - arm * dt)


def not_following(p: SafetyParams, follow):
    """The joints do not move as commanded (by more than ``follow_error_max``)."""
    return jnp.any(jnp.abs(follow) > p.follow_error_max)


def tare_verdict(p: SafetyParams, spread, mean, bias, again):
    """``(steady, bias_ok)`` of a tare window: each component's spread within its
    deadband; the mean within ``tare_force_max``/``tare_torque_max`` of zero (a first
    tare) or within the deadbands of the last ``bias`` (``again``: no applied force)."""
    steady = jnp.all(spread[:3] <= p.force_deadband) & jnp.all(spread[3:] <= p.torque_deadband)
    dev = mean - jnp.where(again, bias, 0)
    f_max = jnp.where(again, p.force_deadband, p.tare_force_max)
    t_max = jnp.where(again, p.torque_deadband, p.tare_torque_max)
    bias_ok = (spatial.safe_norm(dev[:3]) <= f_max) & (spatial.safe_norm(dev[3:]) <= t_max)
    return steady, bias_ok


def sense(p: SafetyParams, s: SensorState, qdot_max, q, h, cmd_prev, dt, ts):
    """One measurement (``q``, raw wrench ``h``) judged and conditioned; ``(state,
    Sensed)``. ``cmd_prev``: the arm's part of the command sent last tick; ``qdot_max``:
    the joints' velocity limits; ``dt``: robot time since the previous measurement."""
    dtype = h.dtype
    dt = jnp.maximum(dt, 0)
    primed = s.primed > 0
    q_fin, h_fin = jnp.all(jnp.isfinite(q)), jnp.all(jnp.isfinite(h))
    q0, h0 = jnp.where(q_fin, q, s.q_last), jnp.where(h_fin, h, s.h_last)

    # The wrench: in the rated range, no faster than physics, never exactly constant.
    in_range = wrench_in_range(p, h0)
    h_rate_ok = ~primed | wrench_rate_ok(p, h0, s.h_prev, s.h_age + jnp.maximum(dt, ts))
    h_ok = h_fin & in_range & h_rate_ok
    same_t = jnp.where(primed & jnp.all(h0 == s.h_last), s.same_t + dt, 0)

    # The joints: no faster than physics, moving when commanded, as commanded.
    arm = cmd_prev
    q_est = s.q_prev + arm * ts
    q_span = s.q_age + jnp.maximum(dt, ts)
    q_rate_ok = ~primed | joint_rate_ok(p, qdot_max, q0, q_est, q_span)
    q_ok = q_fin & q_rate_ok
    dq = jnp.where(primed, q0 - s.q_last, 0)
    stuck = jnp.where(primed & (dq == 0) & (arm != 0), s.stuck + jnp.abs(arm) * dt, 0)
    follow = jnp.where(primed, following_error(p, s.follow, dq, arm, dt), 0)

    bits = [
        ~q_fin | ~h_fin,
        h_fin & ~in_range,
        h_fin & in_range & ~h_rate_ok,
        wrench_stuck(p, same_t),
        q_fin & ~q_rate_ok,
        joint_stuck(p, stuck),
        not_following(p, follow),
    ]
    faults = sum(b.astype(jnp.int32) << i for i, b in enumerate(bits))

    alpha = 1 - jnp.exp(-2 * jnp.pi * p.wrench_cutoff * ts)
    h_lp = jnp.where(primed, jnp.where(h_ok, s.h_lp + alpha * (h0 - s.h_lp), s.h_lp), h0)
    tare, taring, bias, has_bias, acc = _tare(p, s, h0, h_lp, h_ok, dq, arm, dt, ts, primed)
    h_filt = jnp.where(h_ok, s.h_filt + alpha * (h0 - bias - s.h_filt), s.h_filt)
    h_filt = jnp.where(taring > 0, 0, h_filt)
    out = deadband(h_filt, p)
    new = SensorState(
        h_filt, h_lp, bias, has_bias, taring, *acc, jnp.ones((), jnp.int32),
        jnp.where(q_ok, q0, q_est), jnp.where(h_ok, h0, s.h_prev),
        jnp.where(q_ok, 0, s.q_age + dt), jnp.where(h_ok, 0, s.h_age + dt),
        q0, h0, stuck, same_t, follow,
    )  # fmt: skip
    new = jax.tree.map(lambda x, old: x.astype(old.dtype), new, s)
    sensed = Sensed(jnp.where(q_ok, q0, q_est).astype(dtype), out, faults, tare, ~jnp.any(out != 0))
    return new, sensed


def _tare(p, s, h, h_lp, h_ok, dq, arm, dt, ts, primed):
    """The tare: a window of ``tare_time`` robot seconds of plausible samples with the
    robot at rest (commands zero, joints slower than ``rest_speed``), accepted by
    :func:`tare_verdict` (the spread is max - min of the wrench low-passed at
    ``wrench_cutoff``, so noise counts little and a push that starts or ends counts
    fully). Else refused, and a new window starts; the layer holds meanwhile."""
    taring = s.taring > 0
    at_rest = jnp.all(arm == 0) & jnp.all(jnp.abs(dq) <= p.rest_speed * jnp.maximum(dt, ts))
    take = taring & at_rest & h_ok & ((dt > 0) | ~primed)
    first = s.tare_n == 0
    n = s.tare_n + take.astype(jnp.int32)
    total = jnp.where(take, s.tare_sum + h, s.tare_sum)
    lo = jnp.where(take, jnp.where(first, h_lp, jnp.minimum(s.tare_lo, h_lp)), s.tare_lo)
    hi = jnp.where(take, jnp.where(first, h_lp, jnp.maximum(s.tare_hi, h_lp)), s.tare_hi)
    t = s.tare_t + jnp.where(take, jnp.minimum(dt, SAMPLE_SPAN), 0)
    mean = total / jnp.maximum(n, 1).astype(h.dtype)
    again = s.has_bias > 0
    steady, bias_ok = tare_verdict(p, hi - lo, mean, s.h_bias, again)
    window = taring & (n > 0) & (t >= p.tare_time)
    accept = window & steady & bias_ok
    refuse_spread = taring & (n > 0) & ~steady
    refuse_bias = window & steady & ~bias_ok
    status = jnp.select(
        [~taring | accept, refuse_spread, refuse_bias & again, refuse_bias, ~at_rest],
        [
            TARE.index(k)
            for k in ("done", "refused_spread", "refused_force", "refused_bias", "waiting")
        ],
        TARE.index("taring"),
    ).astype(jnp.int32)
    restart = accept | refuse_spread | refuse_bias | (taring & ~at_rest)
    zero = jnp.zeros_like(h)
    acc = (
        jnp.where(restart, 0, n),
        jnp.where(restart, 0, t),
        jnp.where(restart, zero, total),
        jnp.where(restart, zero, lo),
        jnp.where(restart, zero, hi),
    )
    bias = jnp.where(accept, mean, s.h_bias)
    has_bias = jnp.where(accept, 1, s.has_bias)
    return status, jnp.where(accept, 0, s.taring), bias, has_bias, acc
