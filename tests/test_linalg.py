"""Plain-jnp small linear algebra against NumPy/LAPACK, finite differences, and HLO."""

import itertools
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import export

import jaxcollab as jc
from jaxcollab import dls, linalg

from helpers import DTYPE, X64, tol

# Singular-value error relative to sigma_max: LAPACK's own is a few ulps.
SV_TOL = 1e-14 if X64 else 2e-6


def jacobians(seed, m=6, n=7):
    """Random, evenly spread (κ = 100), near-singular, rank-deficient and repeated-value
    m x n matrices."""
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(m, n)) * rng.uniform(0.1, 2.0)
    k = min(m, n)
    U, _ = np.linalg.qr(rng.normal(size=(m, m)))
    V, _ = np.linalg.qr(rng.normal(size=(n, n)))
    spread = (U[:, :k] * np.geomspace(2.0, 0.02, k)) @ V[:k]
    near = J.copy()
    near[-1] = near[0] * (1 + 1e-7)  # two nearly equal rows: sigma_min ~ 1e-7
    scale = np.array([1, 1, 1, 1e-3, 1e-3, 0.0, 0.5])[:m]
    deficient = scale[:, None] * rng.normal(size=(m, n))
    repeated = np.eye(m, n)  # all values 1
    return [J, spread, near, deficient, repeated]


@pytest.mark.parametrize("shape", [(6, 7), (6, 6), (6, 5), (6, 3), (6, 1), (1, 7), (7, 6)])
@pytest.mark.parametrize("seed", range(5))
def test_singular_values_match_lapack(shape, seed):
    for J in jacobians(seed, *shape):
        got = jax.jit(linalg.svdvals)(jnp.asarray(J, DTYPE))
        want = np.linalg.svd(J, compute_uv=False)
        assert got.shape == want.shape
        assert np.all(np.diff(np.asarray(got)) <= 0), "not descending"
        np.testing.assert_allclose(got, want, rtol=0, atol=SV_TOL * want[0])


def test_singular_value_derivative_keeps_the_primal():
    """Under differentiation the values are the primal's, so a loss and its gradient
    see the same numbers."""
    J = jnp.asarray(jacobians(1)[0], DTYPE)
    w, _ = jax.jvp(linalg.svdvals, (J,), (jnp.ones_like(J),))
    np.testing.assert_array_equal(w, linalg.svdvals(J))


def test_jacobi_sweeps_reach_round_off():
    """The fixed number of sweeps is enough: the columns are orthogonal to round-off
    (the cosine between any two that are not themselves round-off), and with one sweep
    fewer than the default already (so the default has a margin); V stays orthogonal."""
    eps = float(jnp.finfo(DTYPE).eps)
    sweeps = linalg.JACOBI_SWEEPS[jnp.dtype(DTYPE).name] - 1
    jacobi = jax.jit(linalg._one_sided_jacobi, static_argnums=1)
    for seed in range(60):  # in float64 one sweep fewer still fails 9 of these 60
        for J in jacobians(seed):
            W, V = jacobi(jnp.asarray(J.T, DTYPE), sweeps)
            W = np.asarray(W, float)
            norms = np.linalg.norm(W, axis=0)
            real = norms > 1e3 * eps * np.linalg.norm(J)
            cos = (W.T @ W)[np.ix_(real, real)] / np.outer(norms[real], norms[real])
            assert np.max(np.abs(cos - np.eye(real.sum()))) <= 10 * eps
            np.testing.assert_allclose(V.T @ V, np.eye(6), atol=10 * SV_TOL)
            np.testing.assert_allclose(
                J.T @ np.asarray(V, float), W, atol=10 * SV_TOL * np.linalg.norm(J)
            )


def test_singular_value_gradient_matches_finite_differences():
    if not X64:
        pytest.skip(
            "finite differences need float64 (a float32 central difference is round-off: eps / h ~ 1e-3 at h = 1e-4); the float64 pass runs it"
        )
    rng = np.random.default_rng(3)
    f = lambda J: linalg.svdvals(J) @ jnp.arange(1.0, 7.0)  # distinct weights
    grad = jax.jit(jax.grad(f))  # compiled, as tuning runs it
    for J in jacobians(3)[:2] + [rng.normal(size=(7, 6))]:  # smooth: distinct, nonzero values
        dJ = rng.normal(size=J.shape)
        _, jvp = jax.jvp(f, (jnp.asarray(J),), (jnp.asarray(dJ),))
        h = 1e-6
        fd = (f(jnp.asarray(J + h * dJ)) - f(jnp.asarray(J - h * dJ))) / (2 * h)
        np.testing.assert_allclose(jvp, fd, rtol=1e-6)
        g = grad(jnp.asarray(J))  # reverse mode: the same derivative
        np.testing.assert_allclose(jnp.sum(g * dJ), jvp, rtol=1e-9)
    total = lambda J: jnp.sum(linalg.svdvals(J))  # the nuclear norm: d/dJ = U V^T
    np.testing.assert_allclose(jax.grad(total)(jnp.eye(6, 7)), np.eye(6, 7), atol=1e-12)
    np.testing.assert_array_equal(grad(jnp.zeros((6, 7))), 0)  # a zero value: 0


def test_sorting_network_sorts_every_zero_one_input():
    """0-1 principle: a comparator network that sorts every 0/1 input sorts all."""
    for n in range(1, 8):
        for bits in itertools.product([0.0, 1.0], repeat=n):
            got = np.asarray(linalg._sort_descending(jnp.asarray(bits)))
            np.testing.assert_array_equal(got, sorted(bits, reverse=True))


@pytest.mark.parametrize("n", [1, 2, 6, 7])
def test_cholesky_and_solve_match_lapack(n):
    rng = np.random.default_rng(n)
    M = rng.normal(size=(n, n + 1))
    A = M @ M.T + 0.01 * np.eye(n)
    b = rng.normal(size=n)
    L = linalg.cholesky(jnp.asarray(A, DTYPE))
    np.testing.assert_allclose(L, np.linalg.cholesky(A), **tol(f64=1e-11, f32=1e-4))
    x = linalg.cho_solve(L, jnp.asarray(b, DTYPE))
    np.testing.assert_allclose(x, np.linalg.solve(A, b), **tol(f64=1e-9, f32=2e-3))


def test_unrolled_solve_gradient_matches_finite_differences():
    if not X64:
        pytest.skip(
            "finite differences need float64 (a float32 central difference is round-off: eps / h ~ 1e-3 at h = 1e-4); the float64 pass runs it"
        )
    rng = np.random.default_rng(0)
    M = rng.normal(size=(6, 7))
    A, dA = M @ M.T + 0.1 * np.eye(6), rng.normal(size=(6, 6))
    dA = dA + dA.T
    b = rng.normal(size=6)
    f = lambda A: linalg.cho_solve(linalg.cholesky(A), jnp.asarray(b))
    _, jvp = jax.jvp(f, (jnp.asarray(A),), (jnp.asarray(dA),))
    h = 1e-6
    fd = (f(jnp.asarray(A + h * dA)) - f(jnp.asarray(A - h * dA))) / (2 * h)
    np.testing.assert_allclose(jvp, fd, rtol=1e-6, atol=1e-9)


# Library calls that end a fusion: LAPACK/cuSOLVER custom calls, and the HLO ops XLA
# hands to cuSOLVER/cuBLAS on GPU.
LIBRARY_OPS = re.compile(
    r"custom_call @\w*(lapack|cusolver|cublas|hipsolver)\w*|stablehlo\.(cholesky|triangular_solve)"
)


def step_module(method, platform):
    robot = jc.load_robot("mobile_lwr4")
    params = jc.ControllerParams.paper("operator", dtype=DTYPE)
    config = jc.ControllerConfig.paper("operator", singular_values=method)
    q0 = jnp.asarray(robot.q_home, DTYPE)
    state = jc.init(robot, params, q0, config)
    inputs = jc.ControllerInputs.create(q0)
    f = jax.jit(lambda *a: jc.step(*a, config))
    return export.export(f, platforms=[platform])(robot, params, state, inputs).mlir_module()


@pytest.mark.parametrize(
    "method, platform", [("jacobi", "cpu"), ("jacobi", "cuda"), ("auto", "cuda")]
)
def test_step_makes_no_library_calls(method, platform):
    """On the GPU (lowered for CUDA here, no GPU needed) the default step is plain
    HLO that XLA can fuse; the check itself sees the calls the LAPACK methods make."""
    found = sorted(set(m.group(0) for m in LIBRARY_OPS.finditer(step_module(method, platform))))
    assert found == [], f"{method} on {platform}: {found}"


def test_gpu_step_has_no_loop():
    """No loop inside the GPU step: a loop's every iteration would be launched on its
    own. The check itself sees the loop of a LAPACK-free program that has one."""
    assert "stablehlo.while" not in step_module("jacobi", "cuda")
    looped = jax.jit(lambda x: jax.lax.fori_loop(0, 3, lambda _, y: 2 * y, x))
    assert "stablehlo.while" in export.export(looped, platforms=["cuda"])(1.0).mlir_module()


def test_library_call_check_sees_lapack_and_cusolver():
    assert LIBRARY_OPS.search(step_module("gram", "cpu"))
    assert LIBRARY_OPS.search(step_module("gram", "cuda"))


def test_methods_agree_on_a_rollout():
    """The plain-jnp path gives the LAPACK path's commands along a closed loop."""
    robot = jc.load_robot("mobile_lwr4")
    params = jc.ControllerParams.paper("operator", dtype=DTYPE)
    from jaxcollab import sim
    from jaxcollab.sim import operators

    scenario = jax.tree.map(
        jnp.asarray, operators.twist_profile(300, 1e-3, speed=0.3, t_start=0.0, t_reverse=0.15)
    )
    q0 = jnp.asarray(robot.q_home, DTYPE)
    out = {}
    for method in ("gram", "jacobi", "svd"):
        config = jc.ControllerConfig.paper("operator", singular_values=method)
        traj = sim.make_rollout(robot, config)(params, scenario, q0, jnp.zeros(3, DTYPE))
        out[method] = traj
    for method in ("jacobi", "svd"):
        np.testing.assert_allclose(
            out[method].q, out["gram"].q, **tol(f64=1e-10, f32=1e-4), err_msg=method
        )
        np.testing.assert_allclose(
            out[method].out.diag.sigma, out["gram"].out.diag.sigma, **tol(f64=1e-10, f32=1e-4)
        )


def test_unknown_method_is_refused():
    with pytest.raises(jc.InvalidConfig, match="method must be one of"):
        dls.singular_values(jnp.eye(6, 7), "qr")
    with pytest.raises(jc.InvalidConfig, match="singular_values must be"):
        jc.ControllerConfig(singular_values="qr")
