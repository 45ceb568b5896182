"""The deactivation state machine of Eq. (21) against the reference, cell by cell."""

import jax.numpy as jnp
import numpy as np

from jaxcollab import deactivation
from jaxcollab.params import DeactivationParams

import reference
from helpers import DTYPE


def test_state_machine_matches_reference():
    rng = np.random.default_rng(0)
    k, n, T = 2, 400, 0.05
    p = DeactivationParams(T_deact=jnp.asarray(T, DTYPE))
    state = deactivation.init(k, DTYPE)
    ref = [[(0.0, 0.0, 1.0) for _ in range(6)] for _ in range(k)]
    a_r = rng.uniform(0, 1, (k, 6))
    ramped = 0
    for i in range(n):
        t = i * 1e-3
        # Real values drift; the virtual one leads or lags at random (sticky sign).
        a_r = np.clip(a_r + rng.normal(0, 0.01, (k, 6)), 0, 1)
        a_v = np.clip(a_r + np.sign(rng.normal(0.2, 1, (k, 6))) * 0.01, 0, 1)
        state, a, ramping = deactivation.update(
            p, state, jnp.asarray(a_r, DTYPE), jnp.asarray(a_v, DTYPE), jnp.asarray(t, DTYPE)
        )
        ramped += int(np.sum(ramping))
        for c in range(k):
            for j in range(6):
                want, ref[c][j] = reference.deactivation_update(
                    ref[c][j], a_r[c, j], a_v[c, j], t, T
                )
                np.testing.assert_allclose(
                    a[c, j], want, atol=1e-9 if DTYPE == jnp.float64 else 1e-5
                )
                np.testing.assert_allclose(state.t_end[c, j], ref[c][j][1], atol=1e-6)
    assert ramped > n  # the ramps ran, so the comparison above covered them


def test_ramp_reaches_one_and_cancels():
    p = DeactivationParams(T_deact=jnp.asarray(2.0, DTYPE))
    state = deactivation.init(1, DTYPE)
    lo, hi = jnp.full((1, 6), 0.1, DTYPE), jnp.full((1, 6), 0.2, DTYPE)
    state, a, ramping = deactivation.update(p, state, lo, hi, jnp.asarray(1.0, DTYPE))  # trigger
    assert np.all(ramping) and np.allclose(a, 0.1)
    state, a, _ = deactivation.update(p, state, lo, hi, jnp.asarray(2.0, DTYPE))  # halfway
    np.testing.assert_allclose(a, 0.1 + 0.9 * 0.5, atol=1e-6)
    state, a, _ = deactivation.update(p, state, lo, lo, jnp.asarray(2.999, DTYPE))
    assert np.all(a > 0.99)
    state, a, ramping = deactivation.update(
        p, state, hi, lo, jnp.asarray(2.9995, DTYPE)
    )  # a_v < a_r
    assert not np.any(ramping) and np.allclose(a, 0.2) and np.all(state.t_end == 0)
