"""The deactivation state machine of Eq. (21) against the reference, cell by cell."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcollab import deactivation, reference
from jaxcollab.params import DeactivationParams

from helpers import DTYPE

TS = 1e-3
# One compilation per rule, then microseconds a sample (the loops below are long).
update = jax.jit(deactivation.update, static_argnames=("ts", "start", "confirm"))


@pytest.mark.parametrize("confirm", [1, 4])
@pytest.mark.parametrize("start", ["real", "last"])
def test_state_machine_matches_reference(start, confirm):
    """Random leads and lags, in runs of random length; confirm = 1 is the paper's rule,
    4 the confirmation extension (runs shorter than 4 start or cancel nothing)."""
    rng = np.random.default_rng(0)
    k, n, T = 2, 600, 0.05
    p = DeactivationParams(T_deact=jnp.asarray(T, DTYPE))
    state = deactivation.init(k, DTYPE)
    ref = [[(0.0, 0.0, 1.0, 0, 0) for _ in range(6)] for _ in range(k)]
    last = np.ones((k, 6))
    a_r = rng.uniform(0, 1, (k, 6))
    sign = np.ones((k, 6))
    ramped = cancelled = 0
    for i in range(n):
        # Real values drift; the virtual one leads or lags (or ties) in runs of 1-8.
        a_r = np.clip(a_r + rng.normal(0, 0.01, (k, 6)), 0, 1)
        flip = rng.uniform(size=(k, 6)) < 0.3
        sign = np.where(flip, rng.choice([-1.0, 0.0, 1.0, 1.0], size=(k, 6)), sign)
        a_v = np.clip(a_r + sign * 0.01, 0, 1)
        was = np.asarray(state.duration) > 0
        state, a, ramping = update(
            p,
            state,
            jnp.asarray(a_r, DTYPE),
            jnp.asarray(a_v, DTYPE),
            i,
            ts=TS,
            start=start,
            confirm=confirm,
        )
        ramped += int(np.sum(ramping))
        cancelled += int(np.sum(was & (np.asarray(state.duration) == 0)))
        # To the host once a sample: 36 indexings of device arrays a sample were slow.
        a, n_start, duration = map(np.asarray, (a, state.n_start, state.duration))
        for c in range(k):
            for j in range(6):
                want, ref[c][j] = reference.deactivation_update(
                    ref[c][j],
                    a_r[c, j],
                    a_v[c, j],
                    i * TS,
                    T,
                    TS,
                    last[c, j] if start == "last" else None,
                    confirm=confirm,
                )
                last[c, j] = want
                np.testing.assert_allclose(
                    a[c, j], want, atol=1e-9 if DTYPE == jnp.float64 else 1e-5
                )
                t_end = float(n_start[c, j]) * TS + float(duration[c, j])
                np.testing.assert_allclose(t_end, ref[c][j][1], atol=1e-6)
    # The ramps ran and were cancelled, so the comparison above covered both.
    assert ramped > n and cancelled > 10


def test_confirmation_counts_leads_less_lags():
    """confirm = 5: idle, leads count up and lags down (not below 0), ties not at all;
    the ramp starts when the count reaches 5. Running, lags count up and cancel it."""
    p = DeactivationParams(T_deact=jnp.asarray(1.0, DTYPE))
    state = deactivation.init(1, DTYPE)
    a_r = jnp.full((1, 6), 0.1, DTYPE)
    lead, tie, lag = a_r + 0.1, a_r, a_r - 0.05
    idle = [lead] * 4 + [lag, tie] + [lag] * 4 + [lead] * 4  # counts 4, 3, 3, 0 ... 4
    for i, a_v in enumerate(idle):
        state, a, ramping = deactivation.update(p, state, a_r, a_v, i, TS, confirm=5)
        assert not np.any(ramping), i
    n = len(idle)
    state, a, ramping = deactivation.update(p, state, a_r, lead, n, TS, confirm=5)
    assert np.all(ramping) and np.all(np.asarray(state.n_start) == n), "the count is 5"
    running = [lag] * 4 + [lead, tie] + [lag]  # counts 4, 3, 3, 4
    for i, a_v in enumerate(running, n + 1):
        state, a, ramping = deactivation.update(p, state, a_r, a_v, i, TS, confirm=5)
        assert np.all(ramping), i
    i = n + 1 + len(running)
    state, a, ramping = deactivation.update(p, state, a_r, lag, i, TS, confirm=5)
    assert not np.any(ramping) and np.allclose(a, 0.1) and np.all(state.duration == 0)
    state, a, ramping = deactivation.update(p, state, a_r, lead, i + 1, TS, confirm=5)
    assert not np.any(ramping), "the count restarts from 0 once cancelled"


@pytest.mark.parametrize("first", ["lead", "tie"])
def test_a_ramp_that_ends_while_leading_is_followed_at_once(first):
    """As under the paper's rule: the first idle sample re-triggers if the virtual arm
    leads there (its leads during the ramp count, up to confirm - 1), and a tie does not."""
    p = DeactivationParams(T_deact=jnp.asarray(0.01, DTYPE))  # 10 samples
    state = deactivation.init(1, DTYPE)
    a_r = jnp.full((1, 6), 0.1, DTYPE)
    lead = a_r + 0.1
    for i in range(5):
        state, a, ramping = deactivation.update(p, state, a_r, lead, i, TS, confirm=5)
    assert np.all(ramping) and np.all(np.asarray(state.n_start) == 4)
    for i in range(5, 15):  # the ramp runs to t_end = 14 ms, the virtual arm leading
        state, a, ramping = deactivation.update(p, state, a_r, lead, i, TS, confirm=5)
        assert np.all(ramping), i
    a_v = lead if first == "lead" else a_r
    state, a, ramping = deactivation.update(p, state, a_r, a_v, 15, TS, confirm=5)
    assert np.all(ramping) == (first == "lead")


def test_ramp_reaches_one_and_cancels():
    p = DeactivationParams(T_deact=jnp.asarray(2.0, DTYPE))
    state = deactivation.init(1, DTYPE)
    lo, hi = jnp.full((1, 6), 0.1, DTYPE), jnp.full((1, 6), 0.2, DTYPE)
    state, a, ramping = deactivation.update(p, state, lo, hi, 1000, TS)  # trigger at 1 s
    assert np.all(ramping) and np.allclose(a, 0.1)
    state, a, _ = deactivation.update(p, state, lo, hi, 2000, TS)  # halfway
    np.testing.assert_allclose(a, 0.1 + 0.9 * 0.5, atol=1e-6)
    state, a, ramping = deactivation.update(p, state, lo, lo, 3000, TS)  # t == t_end
    assert np.all(ramping) and np.all(a == 1), "the paper returns a_r only once t > t_end"
    state, a, ramping = deactivation.update(p, state, lo, lo, 3001, TS)
    assert not np.any(ramping) and np.allclose(a, 0.1)
    state, a, _ = deactivation.update(p, state, lo, hi, 3002, TS)  # re-trigger
    state, a, ramping = deactivation.update(p, state, hi, lo, 3003, TS)  # a_v < a_r: cancel
    assert not np.any(ramping) and np.allclose(a, 0.2) and np.all(state.duration == 0)


@pytest.mark.parametrize("a_r", [0.5, 1e-3])
def test_ties_are_the_same_in_every_dtype(a_r):
    """A lead of 4e-6 relative is a tie (no ramp), one of 2e-5 a lead (a ramp), in
    float64 as in float32: one rule for both precisions, so float64 does not start a
    ramp float32 cannot see (a float64 margin of its own eps triggers on the first)."""
    p = DeactivationParams(T_deact=jnp.asarray(1.0, DTYPE))
    real = jnp.full((1, 6), a_r, DTYPE)
    for lead, ramps in ((4e-6, False), (2e-5, True)):
        virt = jnp.full((1, 6), a_r * (1 + lead), DTYPE)
        _, _, ramping = deactivation.update(p, deactivation.init(1, DTYPE), real, virt, 10, TS)
        assert np.all(np.asarray(ramping) == ramps), (a_r, lead)


def test_exact_times_after_hours_in_float32():
    """Integer sample counts: a ramp 10 h into a run is as exact as at t = 0."""
    p = DeactivationParams(T_deact=jnp.asarray(2.0, jnp.float32))
    state = deactivation.init(1, jnp.float32)
    n0 = 36_000_000  # 10 h at 1 kHz: float32 t would step by 4 ms here
    lo, hi = jnp.full((1, 6), 0.1, jnp.float32), jnp.full((1, 6), 0.2, jnp.float32)
    state, _, _ = deactivation.update(p, state, lo, hi, n0, TS)
    state, a, _ = deactivation.update(p, state, lo, hi, n0 + 1, TS)
    want = reference.interpolate(0.001, 0.0, 2.0, 0.1, 1.0)
    np.testing.assert_allclose(a, want, rtol=1e-4)
    assert float(a[0, 0]) > 0.1


def test_locked_constraint_is_released_by_its_order():
    """Both values saturated at 0 tie under the paper's rule; the order (how deep past
    the threshold) still tells the virtual arm is leaving, so the ramp starts."""
    p = DeactivationParams(T_deact=jnp.asarray(2.0, DTYPE))
    state = deactivation.init(1, DTYPE)
    zero = jnp.zeros((1, 6), DTYPE)
    _, a, ramping = deactivation.update(p, state, zero, zero, 10, TS)
    assert not np.any(ramping), "the paper's rule: a tie, nothing happens"
    deeper, shallower = jnp.full((1, 6), -0.002, DTYPE), jnp.full((1, 6), -0.001, DTYPE)
    state, a, ramping = deactivation.update(p, state, zero, zero, 10, TS, order=(deeper, shallower))
    assert np.all(ramping) and np.all(a == 0)
    state, a, _ = deactivation.update(p, state, zero, zero, 1010, TS, order=(deeper, shallower))
    np.testing.assert_allclose(a, 0.5, atol=1e-6)  # halfway up the ramp
    state, a, ramping = deactivation.update(
        p, state, zero, zero, 1011, TS, order=(shallower, deeper)
    )
    assert not np.any(ramping) and np.all(a == 0), "going deeper again cancels"
