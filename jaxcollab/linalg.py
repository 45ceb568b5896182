"""Small dense linear algebra in plain jnp: fixed work, no LAPACK/cuSOLVER calls.

The controller's matrices are at most 7 x 7 (``J J^T`` is 6 x 6). A library call
(``syevd``, ``gesdd``, ``potrf``, ``trsm``) is an opaque custom call for XLA: every
sample it ends a GPU fusion and launches a kernel of its own, batched or not. The
versions here are unrolled at trace time into element-wise arithmetic over the batch,
so they fuse with the rest of the step on any platform, and differentiate like any jnp
code (the singular values through an explicit JVP). docs/gpu.md has the measurements.

:func:`full_precision` is the one place the library fixes the float32 matmul precision.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np

# Matmul precision of every step and rollout the library builds: full float32 (or
# float64) products, whatever the user's ``jax_default_matmul_precision``. On NVIDIA
# GPUs JAX's default for float32 is TF32 (~1e-3 relative); the controller's
# thresholds and deactivation state machine chatter at that precision (docs/gpu.md).
MATMUL_PRECISION = "highest"

# Cyclic sweeps of the one-sided Jacobi SVD (:func:`svdvals`) of a Jacobian (at most 7
# columns), per dtype. Jacobi converges quadratically once the columns are nearly
# orthogonal; on random, near-singular, rank-deficient and evenly spread (κ = 100)
# Jacobians the largest cosine between two columns reaches round-off within 5 sweeps
# in float32 and 6 in float64 (1e-8 after 5); one more for margin (tests/test_linalg.py).
JACOBI_SWEEPS = {"float32": 6, "float64": 7}


def full_precision(fn):
    """``fn`` traced with matmul precision :data:`MATMUL_PRECISION` (decorator)."""

    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        with jax.default_matmul_precision(MATMUL_PRECISION):
            return fn(*args, **kwargs)

    return wrapped


def _rounds(n):
    """Round-robin pairings of ``range(n)`` (Brent & Luk): ``n - 1`` rounds (``n``
    for odd ``n``) of disjoint pairs, together every pair once; as, per round, each
    index's partner (itself when idle) and whether it is the pair's first."""
    m = n + n % 2
    players = list(range(m))
    rounds = []
    for _ in range(m - 1):
        partner, first = list(range(n)), [False] * n
        for i in range(m // 2):
            p, q = sorted((players[i], players[m - 1 - i]))
            if q < n:
                partner[p], partner[q], first[p] = q, p, True
        # unsigned: constant indices jnp need not check for negative values
        rounds.append((np.array(partner, np.uint32), np.array(first)))
        players = [players[0], players[-1], *players[1:-1]]
    return rounds


def _sort_descending(w):
    """``w`` (n,) in descending order by an odd-even transposition network (min/max
    only: fuses, and differentiates as the sort does)."""
    x = list(jnp.unstack(w)) if w.shape[0] else []
    n = len(x)
    for r in range(n):
        for i in range(r % 2, n - 1, 2):
            x[i], x[i + 1] = jnp.maximum(x[i], x[i + 1]), jnp.minimum(x[i], x[i + 1])
    return jnp.stack(x) if x else w


def _one_sided_jacobi(X, sweeps=None, vectors=True):
    """``W = X V`` with orthogonal columns, and the orthogonal ``V`` (n, n) (``None``
    unless ``vectors``), for ``X`` (m, n), ``m >= n``: Hestenes' one-sided Jacobi. Each
    sweep rotates every pair of columns (p, q) once, in round-robin order, by the plane
    rotation that makes them orthogonal (Golub & Van Loan §8.6.3; Demmel & Veselić
    1992), :data:`JACOBI_SWEEPS` times by default: the disjoint pairs of a round at
    once, as element-wise operations and fixed permutations (no matmul, no loop). The
    columns' norms and inner products are recomputed from the columns every round,
    never from ``X^T X``, so each singular value is accurate to ``ε σ_max``, not to
    ``ε σ_max² / σ_min``. ``V`` is rotated as rows stacked under ``X``: kept apart, its
    chain of rotations (no reduction between them) fuses into one expression that XLA's
    CPU compiler takes minutes on from three sweeps."""
    m, n = X.shape
    A = jnp.concatenate([X, jnp.eye(n, dtype=X.dtype)]) if vectors else X
    tiny = jnp.finfo(X.dtype).tiny
    for _ in range(
        JACOBI_SWEEPS.get(X.dtype.name, JACOBI_SWEEPS["float64"]) if sweeps is None else sweeps
    ):
        for partner, first in _rounds(n):
            A_pi = A[:, partner]  # column i is column partner[i] (static indices)
            X, X_pi = A[:m], A_pi[:m]
            gamma = jnp.sum(X * X_pi, axis=0)  # x_p . x_q, per index
            norm2, norm2_pi = jnp.sum(X * X, axis=0), jnp.sum(X_pi * X_pi, axis=0)
            app, aqq = jnp.where(first, norm2, norm2_pi), jnp.where(first, norm2_pi, norm2)
            small = (jnp.abs(gamma) <= tiny) | (partner == np.arange(n))  # or idle
            zeta = (aqq - app) / (2 * jnp.where(small, 1, gamma))
            t = jnp.where(zeta >= 0, 1, -1) / (jnp.abs(zeta) + jnp.sqrt(1 + zeta * zeta))
            t = jnp.where(small, 0, t).astype(X.dtype)
            c = 1 / jnp.sqrt(1 + t * t)
            s = jnp.where(first, -t * c, t * c)  # x_p <- c x_p - s x_q; x_q <- s x_p + c x_q
            A = A * c[None, :] + A_pi * s[None, :]
    return (A[:m], A[m:]) if vectors else (A, None)


def _as_tall(J):
    """``J`` or ``J^T``, whichever has at least as many rows as columns."""
    return J.T if J.shape[0] < J.shape[1] else J


def _scaled_jacobi(J, vectors=True):
    """``scale``, and :func:`_one_sided_jacobi` of ``_as_tall(J) / scale`` (``scale``:
    the largest ``|J_ij|``, 1 for ``J = 0``; no squared norm over- or underflows)."""
    scale = jnp.max(jnp.abs(J))
    scale = jnp.where(scale > 0, scale, 1)
    return (scale, *_one_sided_jacobi(_as_tall(J) / scale, vectors=vectors))


def _svdvals_primal(J):
    scale, W, _ = _scaled_jacobi(J, vectors=False)
    return _sort_descending(scale * jnp.sqrt(jnp.sum(W * W, axis=0)))


@jax.custom_jvp
def svdvals(J):
    """The ``min(m, n)`` singular values of ``J`` (m, n), descending, by the one-sided
    Jacobi SVD (:func:`_one_sided_jacobi` on ``J`` or ``J^T``): the columns' norms.

    ``J`` is 2-D. Matches ``numpy.linalg.svd`` to ``ε σ_max``, so each value to ``ε κ``
    relative (``tests/test_dls.py``, κ = 100), as LAPACK's SVD; the eigenvalues of
    ``J J^T`` are only accurate to ``ε σ_max² / σ_min``.
    The derivative is ``dσ_i = u_i^T dJ v_i``, as ``jnp.linalg.svd``'s, from the same
    sweeps' ``V``; finite at repeated values, 0 at a zero value.
    """
    return _svdvals_primal(J)


@svdvals.defjvp
def _svdvals_jvp(primals, tangents):
    (J,), (dJ,) = primals, tangents
    scale, W, V = _scaled_jacobi(J)
    norms = jnp.sqrt(jnp.sum(W * W, axis=0))
    # W = X V / scale, so dσ_i = u_i^T dX v_i with u_i = w_i / |w_i| (X = J or J^T alike)
    wdxv = jnp.einsum("ri,rk,ki->i", W, _as_tall(dJ), V, precision=jax.lax.Precision.HIGHEST)
    positive = norms > 0
    dsigma = jnp.where(positive, wdxv / jnp.where(positive, norms, 1), 0)
    order = jnp.argsort(-norms)  # one order for the values and their tangents
    return (scale * norms)[order], dsigma[order]


def cholesky(A):
    """Lower Cholesky factor ``L`` (n, n) of symmetric positive definite ``A``,
    ``A = L L^T``; unrolled (Cholesky-Banachiewicz). Not positive definite: NaN."""
    n = A.shape[-1]
    L = [[None] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            s = A[i, j] - sum((L[i][k] * L[j][k] for k in range(j)), jnp.zeros((), A.dtype))
            L[i][j] = jnp.sqrt(s) if i == j else s / L[j][j]
    zero = jnp.zeros((), A.dtype)
    return jnp.stack([jnp.stack([L[i][j] if j <= i else zero for j in range(n)]) for i in range(n)])


def cho_solve(L, b):
    """``x`` with ``L L^T x = b`` for lower-triangular ``L`` (n, n) and ``b`` (n,):
    forward then back substitution, unrolled."""
    n = L.shape[-1]
    y = []
    for i in range(n):
        y.append((b[i] - sum((L[i, k] * y[k] for k in range(i)), jnp.zeros((), b.dtype))) / L[i, i])
    x = [None] * n
    for i in reversed(range(n)):
        s = sum((L[k, i] * x[k] for k in range(i + 1, n)), jnp.zeros((), b.dtype))
        x[i] = (y[i] - s) / L[i, i]
    return jnp.stack(x)
