"""The interpolator of Eq. (10): reference values and its stated properties."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcollab import quintic
from jaxcollab.reference import interpolate

from helpers import DTYPE, tol


@pytest.mark.parametrize("seed", range(20))
def test_matches_reference(seed):
    rng = np.random.default_rng(seed)
    x_lo, width = rng.uniform(-2, 2), rng.uniform(0.01, 3)
    y_lo, y_hi = rng.uniform(-1, 2, 2)
    c = rng.uniform(x_lo - 1, x_lo + width + 1, 64)
    got = jax.vmap(lambda ci: quintic(ci, x_lo, x_lo + width, y_lo, y_hi))(jnp.asarray(c, DTYPE))
    want = [interpolate(ci, x_lo, x_lo + width, y_lo, y_hi) for ci in c]
    np.testing.assert_allclose(got, want, **tol(got, f32=1e-5))


def test_paper_fig1():
    """Fig. 1: x- = 2, x+ = 10, y- = 1, y+ = 0."""
    f = lambda c: quintic(jnp.asarray(c, DTYPE), 2.0, 10.0, 1.0, 0.0)
    assert f(0.0) == 1 and f(2.0) == 1 and f(10.0) == 0 and f(12.0) == 0
    np.testing.assert_allclose(f(6.0), 0.5, **tol())
    c = jnp.linspace(0.0, 12.0, 241, dtype=DTYPE)
    y = jax.vmap(f)(c)
    assert np.all(np.diff(np.asarray(y)) <= 0), "Fig. 1's f decreases monotonically"
    assert np.all((y >= 0) & (y <= 1))


@pytest.mark.parametrize("y_lo,y_hi", [(0.0, 1.0), (1.0, 0.0), (-2.0, 3.0)])
def test_flat_ends_and_bounds(y_lo, y_hi):
    f = lambda c: quintic(c, 0.5, 1.5, y_lo, y_hi)
    df, d2f = jax.grad(f), jax.grad(jax.grad(f))
    for c in (0.5, 1.5, 0.0, 2.0):
        c = jnp.asarray(c, DTYPE)
        assert abs(df(c)) < 1e-6 and abs(d2f(c)) < 1e-4, c
    c = jnp.linspace(-1.0, 3.0, 401, dtype=DTYPE)
    y = np.asarray(jax.vmap(f)(c))
    assert np.all((y >= min(y_lo, y_hi)) & (y <= max(y_lo, y_hi)))
    steps = np.diff(y) * np.sign(y_hi - y_lo)
    assert np.all(steps >= 0), "monotone"


def test_gradients_finite_everywhere():
    args = [jnp.asarray(v, DTYPE) for v in (0.3, 0.2, 0.4, 0.0, 1.0)]
    for c in (-1e30, 0.2, 0.3, 0.4, 1e30):
        grads = jax.grad(quintic, argnums=(0, 1, 2, 3, 4))(jnp.asarray(c, DTYPE), *args[1:])
        assert all(np.isfinite(g) for g in grads)
    # Inside the band, the gradient wrt the thresholds equals finite differences.
    if DTYPE == jnp.float64:
        g = jax.grad(quintic, argnums=(1, 2))(*args)
        h = 1e-6
        fd1 = (
            quintic(args[0], 0.2 + h, 0.4, 0.0, 1.0) - quintic(args[0], 0.2 - h, 0.4, 0.0, 1.0)
        ) / (2 * h)
        fd2 = (
            quintic(args[0], 0.2, 0.4 + h, 0.0, 1.0) - quintic(args[0], 0.2, 0.4 - h, 0.0, 1.0)
        ) / (2 * h)
        np.testing.assert_allclose(g, [fd1, fd2], rtol=1e-6)
