"""Inverse kinematics by adaptive damped least squares, Eqs. (7)-(9)."""

import functools

import jax
import jax.numpy as jnp
from jax.scipy.linalg import cho_solve

from jaxcollab import linalg, options
from jaxcollab.options import SingularValues
from jaxcollab.params import DlsParams

# How each sample's small linear algebra (the singular values of J and the Cholesky
# solve of Eq. 8) is computed; ``ControllerConfig.singular_values`` picks one.
# "jacobi": plain jnp (one-sided Jacobi SVD of J, unrolled Cholesky), fuses on GPU.
# "gram" / "svd": LAPACK or cuSOLVER custom calls (syevd or gesdd, potrf, trsm).
# "auto": "svd" on the CPU, "jacobi" elsewhere. Both SVDs are accurate to eps sigma_max
# (eps kappa of each value); "gram" to eps sigma_max^2 / sigma_min, too coarse in float32.
METHODS = tuple(m.value for m in SingularValues)


def _check(method):
    return options.parse(SingularValues, method, "method")


def _per_platform(cpu, other, *args):
    """``cpu(*args)`` when lowered for the CPU, else ``other(*args)`` (one branch is
    compiled; both are differentiable)."""
    return jax.lax.platform_dependent(*args, cpu=cpu, default=other)


def for_backend(method, backend=None):
    """``method`` with ``"auto"`` replaced by what it stands for on ``backend``
    (default: JAX's default backend): ``"svd"`` on the CPU, ``"jacobi"`` elsewhere.

    For programs that run where they are traced (rollouts, tuning). ``"auto"`` itself
    keeps both branches under ``platform_dependent`` so that one trace lowers for any
    platform (``jax.export``), but tracing, differentiating and batching the unused
    plain-jnp branch took half the tracing time of a tuning step on the CPU."""
    method = _check(method)
    if method != "auto":
        return method
    return "svd" if (backend or jax.default_backend()) == "cpu" else "jacobi"


def singular_values(J, method="auto"):
    """The ``min(6, nj)`` singular values of ``J``, descending (see :data:`METHODS`).

    ``"jacobi"``: the one-sided Jacobi SVD in plain jnp (:func:`jaxcollab.linalg.svdvals`);
    ``"svd"``: ``jnp.linalg.svd``; ``"gram"``: square roots of the eigenvalues of the
    smaller Gram matrix (``J J^T`` or ``J^T J``) by LAPACK's ``syevd``. They agree up
    to the Gram method's round-off, relative to ``σ_max² / σ_min``: in float32 about
    1e-5 of the smallest here, and of μ (Eq. 12), which then decides the sample of a
    deactivation; the SVDs' is relative to ``σ_max`` (``tests/test_dls.py``). Gradients
    exist everywhere (also at repeated values: only the values are differentiated);
    the smallest is non-smooth where the two smallest cross.
    """
    method = _check(method)
    if method == "auto":
        part = functools.partial
        return _per_platform(
            part(singular_values, method="svd"), part(singular_values, method="jacobi"), J
        )
    if method == "svd":
        return jnp.linalg.svd(J, compute_uv=False)
    if method == "jacobi":
        return linalg.svdvals(J)
    G = J @ J.T if J.shape[1] >= 6 else J.T @ J
    w = jnp.linalg.eigvalsh(G)[::-1]
    positive = w > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, w, 1)), 0)


def damping_factor(p: DlsParams, sigma_m):
    r"""Damping ``λ²``, Eq. (9): 0 above ``eps``, ``(1 - (σm/ε)²) λ̄²`` below."""
    return jnp.where(sigma_m >= p.eps, 0, (1 - (sigma_m / p.eps) ** 2) * p.lambda_max**2)


def _spd_solver(A, method):
    """``b -> A^-1 b`` for symmetric positive definite ``A``, factored once."""
    lapack = lambda L, b: cho_solve((L, True), b)
    if method == "jacobi":
        L = linalg.cholesky(A)
        return lambda b: linalg.cho_solve(L, b)
    if method != "auto":
        L = jnp.linalg.cholesky(A)
        return lambda b: lapack(L, b)
    L = _per_platform(jnp.linalg.cholesky, linalg.cholesky, A)
    return lambda b: _per_platform(lapack, linalg.cho_solve, L, b)


def operator(J, lambda2, method="auto"):
    r"""``T(q) = J^T (J J^T + λ² I)^-1`` of Eq. (8), as a function of a twist (6,).

    Factors once (Cholesky: LAPACK's or the unrolled :func:`jaxcollab.linalg.cholesky`
    by ``method``, as for :func:`singular_values`; never an explicit inverse) and
    returns ``xdot -> qdot``. For an arm with fewer than six joints ``J J^T`` is
    singular, so the same operator is written for tall ``J``: ``(J^T J + λ² I)^-1 J^T``
    (equal for ``λ > 0``, the pseudo-inverse at ``λ = 0``). ``λ²`` must make the
    system positive definite, which Eq. (9) guarantees for ``ε, λ̄ > 0``.
    """
    method = _check(method)
    nj = J.shape[1]
    if nj >= 6:
        solve = _spd_solver(J @ J.T + lambda2 * jnp.eye(6, dtype=J.dtype), method)
        return lambda xdot: J.T @ solve(xdot)
    solve = _spd_solver(J.T @ J + lambda2 * jnp.eye(nj, dtype=J.dtype), method)
    return lambda xdot: solve(J.T @ xdot)
