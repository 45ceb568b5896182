"""Inverse kinematics by adaptive damped least squares, Eqs. (7)-(9)."""

import jax.numpy as jnp
from jax.scipy.linalg import cho_factor, cho_solve

from jaxcollab.params import DlsParams


def singular_values(J, method="svd"):
    """The ``min(6, nj)`` singular values of ``J``, descending.

    ``"svd"``: ``jnp.linalg.svd``. ``"gram"``: square roots of the eigenvalues of the
    smaller Gram matrix (``J J^T`` or ``J^T J``); equal up to round-off (~1e-7 relative
    in float32 for the smallest) and much cheaper on GPUs. Gradients exist everywhere
    for both (also at repeated values: only the values are differentiated); the
    smallest is non-smooth where the two smallest cross.
    """
    if method == "svd":
        return jnp.linalg.svd(J, compute_uv=False)
    G = J @ J.T if J.shape[1] >= 6 else J.T @ J
    w = jnp.linalg.eigvalsh(G)[::-1]
    positive = w > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, w, 1)), 0)


def damping_factor(p: DlsParams, sigma_m):
    r"""Damping ``λ²``, Eq. (9): 0 above ``eps``, ``(1 - (σm/ε)²) λ̄²`` below."""
    return jnp.where(sigma_m >= p.eps, 0, (1 - (sigma_m / p.eps) ** 2) * p.lambda_max**2)


def operator(J, lambda2):
    r"""``T(q) = J^T (J J^T + λ² I)^-1`` of Eq. (8), as a function of a twist (6,).

    Factors once (Cholesky; never an explicit inverse) and returns ``xdot -> qdot``.
    For an arm with fewer than six joints ``J J^T`` is singular, so the same operator
    is written for tall ``J``: ``(J^T J + λ² I)^-1 J^T`` (equal for ``λ > 0``, the
    pseudo-inverse at ``λ = 0``). ``λ²`` must make the system positive definite,
    which Eq. (9) guarantees for ``ε, λ̄ > 0``.
    """
    nj = J.shape[1]
    if nj >= 6:
        factor = cho_factor(J @ J.T + lambda2 * jnp.eye(6, dtype=J.dtype))
        return lambda xdot: J.T @ cho_solve(factor, xdot)
    factor = cho_factor(J.T @ J + lambda2 * jnp.eye(nj, dtype=J.dtype))
    return lambda xdot: cho_solve(factor, J.T @ xdot)
