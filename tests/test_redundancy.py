"""Velocity-limit scaling (extension of Eqs. 3-6): values, and finite derivatives for
commands of any size (float32 once overflowed on tiny velocities)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcollab import redundancy

from helpers import DTYPE, tol


def test_scale_to_limits_values():
    v = jnp.asarray([0.5, -2.0, 0.1], DTYPE)
    v_max = jnp.asarray([1.0, 1.0, 1.0], DTYPE)
    scaled, scale = redundancy.scale_to_limits(v, v_max)
    np.testing.assert_allclose(scale, 0.5, **tol())
    np.testing.assert_allclose(scaled, v / 2, **tol())
    np.testing.assert_allclose(redundancy.scale_to_limits(v / 4, v_max)[1], 1.0, **tol())


@pytest.mark.parametrize("size", [0.0, 1e-38, 1e-24, 1e-12, 1e-3, 5.0])
def test_scale_to_limits_derivatives_are_finite(size):
    v_max = jnp.asarray([1.0, 2.0, 3.0], DTYPE)
    f = lambda x: jnp.sum(
        redundancy.scale_to_limits(x * jnp.asarray([1.0, 0.5, 0.0], DTYPE), v_max)[0]
    )
    x = jnp.asarray(size, DTYPE)
    assert np.isfinite(jax.grad(f)(x)) and np.isfinite(jax.jvp(f, (x,), (jnp.ones_like(x),))[1])
