"""Constraint deactivation through a virtual arm, Eqs. (18)-(21)."""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxcollab.interpolation import quintic
from jaxcollab.params import DeactivationParams


class DeactivationState(NamedTuple):
    """Per (constraint, direction) ramp of Eq. (21); all (k, 6)."""

    t_start: jax.Array  # time the ramp was triggered [s]
    t_end: jax.Array  # time the ramp reaches 1 [s]; 0 when idle or cancelled
    a_start: jax.Array  # the real value a_r when triggered


def init(k, dtype=None) -> DeactivationState:
    """Idle ramps for ``k`` constraints (``t_end = 0``, SPEC §7)."""
    z = jnp.zeros((k, 6), dtype)
    return DeactivationState(t_start=z, t_end=z, a_start=jnp.ones_like(z))


def virtual_joints(q, qdot_full, ts):
    """``q_v = T(q) xdot Ts + q``, Eq. (18), with ``qdot_full = T(q) xdot``."""
    return q + qdot_full * ts


def update(p: DeactivationParams, state: DeactivationState, a_real, a_virt, t):
    r"""One sample of Eq. (21) for every (constraint, direction).

    Idle (``t >= t_end``): a virtual value above the real one (``a_v > a_r``, the
    twist leads away from the constraint) triggers a ramp ``t_start = t``,
    ``t_end = t + T_deact``, ``a_start = a_r``. Running: ``a`` follows
    ``f(t, t_start, t_end, a_start, 1)`` unless ``a_v < a_r``, which cancels it
    (``t_end = 0``, ``a = a_r``). Otherwise ``a = a_r``.

    The comparisons are made in the working dtype on the interpolator's outputs,
    which keep relative precision near 0 (see ``interpolation.quintic``); they pass
    no gradient (gradients flow through ``a_r`` and the ramp).

    Returns:
        ``(state, a (k, 6), ramping (k, 6) bool)``.
    """
    running = t < state.t_end
    cancel = running & (a_virt < a_real)
    trigger = ~running & (a_virt > a_real)
    ramping = (running & ~cancel) | trigger
    t_start = jnp.where(trigger, t, state.t_start)
    t_end = jnp.where(trigger, t + p.T_deact, jnp.where(cancel, 0, state.t_end))
    a_start = jnp.where(trigger, a_real, state.a_start)
    # A valid interval even where the ramp is idle, so no NaN reaches the gradient.
    ramp = quintic(t, t_start, jnp.where(ramping, t_end, t_start + 1), a_start, 1)
    a = jnp.where(ramping, ramp, a_real)
    return DeactivationState(t_start, t_end, a_start), a, ramping
