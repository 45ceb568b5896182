"""Adaptive damped least squares, Eqs. (7)-(9), against the reference and its axioms."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcollab import dls, reference
from jaxcollab.params import DlsParams

from helpers import DTYPE, tol


@pytest.mark.parametrize("seed", range(20))
def test_damping_factor_matches_reference(seed):
    rng = np.random.default_rng(seed)
    p = DlsParams(
        eps=jnp.asarray(rng.uniform(0.05, 0.2), DTYPE), lambda_max=jnp.asarray(0.1, DTYPE)
    )
    s = rng.uniform(0.0, 0.3, size=32)
    got = jax.vmap(dls.damping_factor, in_axes=(None, 0))(p, jnp.asarray(s, DTYPE))
    want = [reference.damping_factor(si, float(p.eps), float(p.lambda_max)) for si in s]
    np.testing.assert_allclose(got, want, **tol(got, f32=1e-6))


METHODS = ["jacobi", "gram", "svd", "auto"]


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("nj", [2, 6, 7])
@pytest.mark.parametrize("seed", range(5))
def test_operator_is_pseudo_inverse_when_undamped(nj, seed, method):
    rng = np.random.default_rng(seed)
    U, _, Vt = np.linalg.svd(rng.normal(size=(6, nj)), full_matrices=False)
    J = U @ np.diag(rng.uniform(0.3, 2.0, min(6, nj))) @ Vt  # condition number <= ~7
    v = np.random.default_rng(seed + 100).normal(size=6)
    T = dls.operator(jnp.asarray(J, DTYPE), jnp.asarray(0.0, DTYPE), method)
    got = T(jnp.asarray(v, DTYPE))
    np.testing.assert_allclose(got, np.linalg.pinv(J) @ v, **tol(f64=1e-9, f32=2e-4))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("nj", [2, 7])
def test_damped_operator_matches_reference_and_is_bounded(nj, method):
    rng = np.random.default_rng(nj)
    J = rng.normal(size=(6, nj))
    J[:, -1] = J[:, 0] * 1.0001  # nearly singular
    lam2 = 0.01
    T = jax.vmap(
        dls.operator(jnp.asarray(J, DTYPE), jnp.asarray(lam2, DTYPE), method), in_axes=1, out_axes=1
    )(jnp.eye(6, dtype=DTYPE))
    want = np.stack([reference.dls(J, lam2, e) for e in np.eye(6)], axis=1)
    np.testing.assert_allclose(T, want, **tol(f64=1e-9, f32=1e-3))
    assert np.linalg.norm(np.asarray(T, float), 2) <= 1 / (2 * np.sqrt(lam2)) + 1e-6


@pytest.mark.parametrize("method", METHODS)
def test_singular_values_gradient_finite_at_repeated_values(method):
    J = jnp.zeros((6, 7), DTYPE).at[:6, :6].set(jnp.eye(6, dtype=DTYPE))  # all sigma = 1
    sv = lambda J: dls.singular_values(J, method)
    g = jax.grad(lambda J: jnp.prod(sv(J)) + sv(J)[-1])(J)
    assert np.all(np.isfinite(g))


@pytest.mark.parametrize("method", ["gram", "jacobi", "auto"])
@pytest.mark.parametrize("nj", [2, 6, 7])
def test_singular_values_equal_svd(nj, method):
    rng = np.random.default_rng(nj)
    for _ in range(10):
        J = jnp.asarray(rng.normal(size=(6, nj)), DTYPE)
        np.testing.assert_allclose(
            dls.singular_values(J, method), dls.singular_values(J, "svd"), **tol(f64=1e-9, f32=1e-4)
        )
    J = jnp.zeros((6, 7), DTYPE).at[:3, :3].set(jnp.eye(3, dtype=DTYPE))  # rank 3, repeated
    g = jax.grad(lambda J: jnp.sum(dls.singular_values(J, method)))(J)
    assert np.all(np.isfinite(g))


def test_auto_is_accurate_relative_to_each_singular_value():
    """``"auto"`` resolves each singular value to round-off relative to ``σ_max`` (``eps κ``
    of the smallest) on the CPU and on the GPU ("jacobi"), not to ``σ_max² / σ_min``
    as the Gram method does (``eps κ²``: in float32 1e-3 here, enough to decide a
    deactivation's sample): the reference is float64 SVD of the same (rounded) matrix,
    κ = 100."""
    rng = np.random.default_rng(3)
    sigma = np.geomspace(2.0, 0.02, 6)
    eps, kappa = float(jnp.finfo(DTYPE).eps), sigma[0] / sigma[-1]
    for _ in range(10):
        U, _ = np.linalg.qr(rng.normal(size=(6, 6)))
        V, _ = np.linalg.qr(rng.normal(size=(7, 7)))
        J = jnp.asarray((U * sigma) @ V[:6], DTYPE)
        ref = np.linalg.svd(np.asarray(J, np.float64), compute_uv=False)
        for method in ("svd", "jacobi", "auto"):  # rollouts' CPU, GPU; jc.step's
            got = np.asarray(jax.jit(dls.singular_values, static_argnums=1)(J, method), float)
            assert np.max(np.abs(got / ref - 1)) < 10 * eps * kappa, method
            assert abs(np.prod(got) / np.prod(ref) - 1) < 10 * eps * kappa  # μ, Eq. (12)


@pytest.mark.parametrize("method", METHODS)
def test_singular_value_and_operator_gradients_match_finite_differences(method):
    if DTYPE != jnp.float64:
        pytest.skip(
            "finite differences need float64 (a float32 central difference is round-off: eps / h ~ 1e-3 at h = 1e-4); the float64 pass runs it"
        )
    rng = np.random.default_rng(7)
    J, dJ = rng.normal(size=(6, 7)), rng.normal(size=(6, 7))
    v = jnp.asarray(rng.normal(size=6))
    f = lambda J: jnp.concatenate(
        [dls.singular_values(J, method), dls.operator(J, jnp.asarray(0.01), method)(v)]
    )
    _, jvp = jax.jvp(f, (jnp.asarray(J),), (jnp.asarray(dJ),))
    h = 1e-6
    fd = (f(jnp.asarray(J + h * dJ)) - f(jnp.asarray(J - h * dJ))) / (2 * h)
    np.testing.assert_allclose(jvp, fd, rtol=1e-6, atol=1e-8)
    g = jax.grad(lambda J: f(J) @ jnp.arange(13.0))(jnp.asarray(J))  # reverse mode too
    np.testing.assert_allclose(jnp.sum(g * dJ), jvp @ jnp.arange(13.0), rtol=1e-9)


def test_auto_is_decided_for_the_backend_that_runs_it():
    """Rollouts decide "auto" when traced (one branch traced, not both); the CPU's is
    the LAPACK path, the GPU's the plain-jnp one; named methods pass unchanged."""
    assert dls.for_backend("auto", "cpu") == "svd"
    assert dls.for_backend("auto", "gpu") == "jacobi"
    assert dls.for_backend("svd", "gpu") == "svd"
    assert dls.for_backend("auto") == dls.for_backend("auto", jax.default_backend())
    J = jax.random.normal(jax.random.key(0), (6, 7), DTYPE)
    np.testing.assert_array_equal(  # "auto" lowers the branch for_backend names
        jax.jit(lambda J: dls.singular_values(J, "auto"))(J),
        jax.jit(lambda J: dls.singular_values(J, dls.for_backend("auto")))(J),
    )
    with pytest.raises(Exception, match="method must be one of"):
        dls.for_backend("qr")
