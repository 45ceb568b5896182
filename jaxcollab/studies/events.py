"""Activations and deactivations of a rollout: the one definition that the metrics
(``metrics.events``) and the paper's experiments (``experiments.find_events``) share.

A constraint *activates* when ``a``, merged over the directions the base can take over
(Eq. 6: vx, vy, wz), leaves 1, and *deactivates* when it comes back. Each event is
confirmed by hysteresis and dated at its onset:

- ``a`` is *active* once it falls below ``1 - A_ON`` and *free* again once it is back at
  ``1 - A_OFF`` or above (at the start of a run it is free). Round-off flicker near 1
  (float32: ~1e-7) never crosses ``1 - A_ON``, so it makes no event.
- An activation (free -> active) is dated where the base starts to move: the first
  sample below 1 after ``a`` was last at 1 for ``GAP`` in a row, or after it first came
  back to 1 in that free period if later (the period's first sample if neither). Single
  samples at 1 amid round-off flicker as ``a`` leaves 1 do not move the date; a flicker
  long before, ended by ``GAP`` at 1, does not either.
- A deactivation (active -> free) is dated where the Eq. (21) ramp that brought ``a``
  back started: the first sample of the run of ramping samples (any constraint, any of
  those directions) that holds the moment ``a`` became free, but not before the
  activation it ends (where ``a`` came back with no ramp running: that moment).

Pure ``jax.numpy`` on time-major arrays, so it runs under ``jit`` and ``vmap`` in the
metrics and on NumPy arrays in the experiments; it passes no gradient.
"""

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollab.redundancy import SHARED

A_ON, A_OFF = 1e-3, 1e-5  # a < 1 - A_ON: active; a >= 1 - A_OFF: free again
GAP = 0.05  # [s] a back at 1 this long ends an excursion below 1


def merged(a, ramping, constraint=None):
    """What :func:`detect` reads, from a rollout's ``out.a`` (n, 6) and
    ``diag.ramping`` (n, k, 6): the smallest ``a`` over vx, vy, wz (n,), and whether
    an Eq. (21) ramp runs on one of them (n,). ``constraint`` (an index into the
    config's constraints): that constraint's own ``a_each`` (n, k, 6) is passed as
    ``a`` and only its ramps count."""
    a = jnp.asarray(a)
    ramping = jnp.asarray(ramping)
    if constraint is not None:
        a, ramping = a[:, constraint], ramping[:, constraint : constraint + 1]
    return a[:, SHARED].min(axis=-1), ramping[:, :, SHARED].any(axis=(-2, -1))


def _before(x, first):
    """``x`` shifted one sample later, ``first`` at sample 0."""
    return jnp.concatenate([jnp.full((1,), first, x.dtype), x[:-1]])


def detect(a, ramping, ts):
    """The events of ``a`` (n,) given ``ramping`` (n,) bool (see :func:`merged`),
    sampled every ``ts`` [s].

    Returns:
        ``(activations, deactivations)``: (n,) bool, True at each event's onset sample.
    """
    a = jax.lax.stop_gradient(jnp.asarray(a))
    ramping = jnp.asarray(ramping, bool)
    n = a.shape[0]
    i = jnp.arange(n)
    last = lambda x: jax.lax.cummax(jnp.where(x, i, -1))  # latest sample <= i where x
    following = lambda x: jax.lax.cummin(jnp.where(x, i, n), reverse=True)  # first >= i
    on, off = a < 1 - A_ON, a >= 1 - A_OFF
    # The hysteresis state after each sample: free if the latest threshold crossed was
    # the upper one (free from the start, before either).
    free = last(off) >= last(on)
    was_free = _before(free, True)
    act, deact = on & was_free, off & ~was_free  # the samples that confirm an event

    # Activation onsets: the first sample below 1 after the latest anchor in the free
    # period (from its first sample, or 0): a sample GAP into a run at 1, or the first
    # sample at 1.
    start = jnp.maximum(last(deact), 0)
    one = a >= 1
    in_run = i - last(one & ~_before(one, False)) + 1  # samples at 1 so far, in a row
    long_one = last(one & (in_run >= max(1, int(round(GAP / ts)))))
    first_one = following(one)[start]
    anchor = jnp.maximum(long_one, jnp.where(first_one < i, first_one, -1))
    act_onset = jnp.where(anchor >= start, following(a < 1)[jnp.clip(anchor, 0, n - 1)], start)

    # Deactivation onsets: the start of the ramping run at that sample, not before the
    # activation that the deactivation ends.
    run_start = last(ramping & ~_before(ramping, False))
    deact_onset = jnp.where(ramping, jnp.maximum(run_start, last(act)), i)

    mark = lambda confirmed, onset: (
        jnp.zeros(n, bool).at[jnp.where(confirmed, onset, n)].set(True, mode="drop")
    )
    return mark(act, act_onset), mark(deact, deact_onset)


def times(mask, ts):
    """The event times [s] of a :func:`detect` mask, as a list of floats (host side)."""
    return [float(k * ts) for k in np.flatnonzero(np.asarray(mask))]
