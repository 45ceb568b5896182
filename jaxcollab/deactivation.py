"""Constraint deactivation through a virtual arm, Eqs. (18)-(21)."""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxcollab.interpolation import quintic
from jaxcollab.params import DeactivationParams


class DeactivationState(NamedTuple):
    """Per (constraint, direction) ramp of Eq. (21); all (k, 6).

    Times are kept as integer sample counts so that ``t - t_start`` is exact at any
    run length (float32 cannot resolve 1 ms after 4.7 h).
    """

    n_start: jax.Array  # int32: sample at which the ramp was triggered (t_start / Ts)
    duration: jax.Array  # t_end - t_start of the running ramp [s]; 0: idle or cancelled
    a_start: jax.Array  # value the ramp starts from
    a_last: jax.Array  # the value output at the previous sample
    leads: jax.Array  # int32: samples the virtual arm led less those it lagged, in [0, N]
    lags: jax.Array  # int32: while a ramp runs, samples it lagged less those it led


# Relative difference between the virtual and the real arm's values below which they
# tie (no lead, no lag), in every dtype: 64 float32 ulps near 1 (docs/method.md §7).
TIE = 64 * float(jnp.finfo(jnp.float32).eps)


def init(k, dtype=None) -> DeactivationState:
    """Idle ramps for ``k`` constraints."""
    z, n = jnp.zeros((k, 6), dtype), jnp.zeros((k, 6), jnp.int32)
    return DeactivationState(n, z, jnp.ones_like(z), jnp.ones_like(z), n, n)


def confirm_samples(confirm, ts):
    """Eq. (21)'s confirmation time ``confirm`` [s] as a whole number of samples, at
    least 1 (1: the paper's rule, which acts on the first sample)."""
    return max(1, int(round(confirm / ts)))


def virtual_joints(q, qdot_full, ts):
    """``q_v = T(q) xdot Ts + q``, Eq. (18), with ``qdot_full = T(q) xdot``."""
    return q + qdot_full * ts


def update(
    p: DeactivationParams,
    state: DeactivationState,
    a_real,
    a_virt,
    n,
    ts,
    start="real",
    order=None,
    confirm=1,
):
    r"""One sample ``n`` (time ``t = n Ts``) of Eq. (21) for every (constraint, direction).

    Idle: a virtual value above the real one (``a_v > a_r``: the twist leads away from
    the constraint) triggers a ramp, ``t_start = t``, ``t_end = t + T_deact``,
    ``a_start = a_r`` (``start="real"``, docs/method.md §7) or the previous output
    (``start="last"``, an extension that keeps ``a`` continuous when a ramp ends
    inside the band and re-triggers at once). Running (``t <= t_end``, as in the
    paper): ``a = f(t, t_start, t_end, a_start, 1)`` unless ``a_v < a_r``, which cancels
    it (``a = a_r``). Otherwise ``a = a_r``.

    ``confirm = N`` (an extension, docs/method.md §7): ``leads`` goes up by one on each
    sample where ``a_v > a_r`` and down by one (not below 0) where ``a_v < a_r``; idle,
    the ramp starts when it reaches ``N`` (and it restarts from 0). Running, ``lags``
    counts the other way and cancels the ramp at ``N`` (both restart from 0), while
    ``leads`` stops at ``N - 1``: a ramp that ends while the virtual arm still leads is
    followed at once by the next, as under the paper's rule. Ties change neither count.
    ``N = 1`` is the paper's rule.

    The comparisons use the working dtype on the interpolator's outputs, which keep
    relative precision near 0 (see ``interpolation.quintic``), and treat differences
    below :data:`TIE` ``max(a_v, a_r)`` as ties, in float32 and float64 alike (~8e-6
    near 1: float32's round-off jitter would otherwise trigger and cancel ramps at
    random, and a float64-only margin made float64 start ramps samples earlier than
    float32). They pass no gradient (gradients flow through ``a_r``, ``a_start`` and
    the ramp's duration).

    ``order = (o_r, o_v)``, when given, is what is compared instead of ``(a_r, a_v)``:
    equal to the values except where a constraint is saturated at 0, where it says
    how deep the measure is (the paper's rule would tie there forever).

    Returns:
        ``(state, a (k, 6), ramping (k, 6) bool)``.
    """
    dtype = a_real.dtype
    elapsed = (n - state.n_start).astype(dtype) * ts
    # t <= t_end, to half a sample: t sits on the sample grid, t_end may fall on it.
    running = (state.duration > 0) & (elapsed <= state.duration + 0.5 * ts)
    # Ties within round-off (relative, so tiny values near a locked constraint still
    # compare) are no change: float32 jitter near a = 1 must not trigger or cancel.
    o_r, o_v = (a_real, a_virt) if order is None else order
    margin = TIE * jnp.maximum(jnp.abs(o_v), jnp.abs(o_r))
    step = (o_v > o_r + margin).astype(jnp.int32) - (o_v < o_r - margin).astype(jnp.int32)
    leads = jnp.clip(state.leads + step, 0, jnp.where(running, confirm - 1, confirm))
    lags = jnp.where(running, jnp.clip(state.lags - step, 0, confirm), 0)
    cancel = running & (lags == confirm)
    trigger = ~running & (leads == confirm)
    leads, lags = jnp.where(trigger | cancel, 0, leads), jnp.where(cancel, 0, lags)
    ramping = (running & ~cancel) | trigger
    n_start = jnp.where(trigger, n, state.n_start)
    duration = jnp.where(trigger, p.T_deact, jnp.where(cancel, 0, state.duration))
    a_start = jnp.where(trigger, a_real if start == "real" else state.a_last, state.a_start)
    elapsed = (n - n_start).astype(dtype) * ts
    # A valid interval even where idle, so no NaN reaches values or gradients.
    ramp = quintic(elapsed, 0, jnp.where(ramping, duration, 1), a_start, 1)
    a = jnp.where(ramping, ramp, a_real)
    return DeactivationState(n_start, duration, a_start, a, leads, lags), a, ramping
