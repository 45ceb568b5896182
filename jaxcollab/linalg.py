"""Small dense linear algebra in plain jnp: fixed work, no LAPACK/cuSOLVER calls.

The controller's matrices are at most 7 x 7 (``J J^T`` is 6 x 6). A library call
(``syevd``, ``gesdd``, ``potrf``, ``trsm``) is an opaque custom call for XLA: every
sample it ends a GPU fusion and launches a kernel of its own, batched or not. The
versions here are unrolled at trace time into element-wise arithmetic over the batch,
so they fuse with the rest of the step on any platform, and differentiate like any jnp
code (the eigenvalues through an explicit JVP). docs/gpu.md has the measurements.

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

# Cyclic Jacobi sweeps for the eigenvectors of a symmetric n x n (n <= 7) matrix (the
# derivative of :func:`eigvalsh`). Jacobi converges quadratically once off-diagonal
# entries are small; on 6 x 6 Gram matrices of random, near-singular and rank-deficient
# Jacobians the off-diagonal norm reaches float64 round-off (~1e-15 of the norm) within
# 5 sweeps; one more for margin (tests/test_linalg.py).
JACOBI_SWEEPS = 6

# Bisection's halvings (:func:`tridiagonal_eigvalsh`) unrolled (True: no loop inside
# the step, nothing to launch per halving on a GPU, but several times the compilation)
# or as a loop (False: compiled once, the step compiles about as fast as with Jacobi).
# None: unrolled on GPUs, a loop on the CPU. docs/gpu.md has both timed.
BISECTION_UNROLL = None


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


def jacobi_eigh(A, sweeps=JACOBI_SWEEPS):
    """Eigenvalues (unsorted) and eigenvectors (columns) of symmetric ``A`` (n, n).

    ``sweeps`` cyclic sweeps; each sweep applies, in round-robin order, one rotation
    per pair (p, q) that zeros ``A[p, q]`` (Golub & Van Loan, Alg. 8.4.2 and §8.5.4),
    the disjoint rotations of a round at once, as element-wise operations and fixed
    permutations (no matmul, no loop). ``A = V diag(w) V^T``. Not differentiated:
    :func:`eigvalsh`'s derivative uses its ``V``.
    """
    n = A.shape[-1]
    A = (A + A.T) / 2
    V = jnp.eye(n, dtype=A.dtype)
    tiny = jnp.finfo(A.dtype).tiny
    eye = np.eye(n, dtype=bool)
    diagonal = lambda M: jnp.sum(jnp.where(eye, M, 0), axis=1)  # no gather
    for _ in range(sweeps):
        for partner, first in _rounds(n):
            A_pi = A[partner]  # row i is row partner[i] (the only gathers: static indices)
            apq = diagonal(A_pi)  # the pair's (p, q) entry, per index
            d = diagonal(A)
            d_pi = jnp.sum(jnp.where(eye[partner], d[None, :], 0), axis=1)  # d[partner]
            app, aqq = jnp.where(first, d, d_pi), jnp.where(first, d_pi, d)
            small = (jnp.abs(apq) <= tiny) | (partner == np.arange(n))  # or idle
            tau = (aqq - app) / (2 * jnp.where(small, 1, apq))
            t = jnp.where(tau >= 0, 1, -1) / (jnp.abs(tau) + jnp.sqrt(1 + tau * tau))
            t = jnp.where(small, 0, t).astype(A.dtype)
            c = 1 / jnp.sqrt(1 + t * t)
            s = jnp.where(first, -t * c, t * c)  # row p: c a_p - s a_q; row q: s a_p + c a_q
            A = c[:, None] * A + s[:, None] * A_pi
            A = A * c[None, :] + A[:, partner] * s[None, :]
            V = V * c[None, :] + V[:, partner] * s[None, :]
    return diagonal(A), V


def _sort_descending(w):
    """``w`` (n,) in descending order by an odd-even transposition network (min/max
    only: fuses, and differentiates as the sort does)."""
    x = list(jnp.unstack(w)) if w.shape[0] else []
    n = len(x)
    for r in range(n):
        for i in range(r % 2, n - 1, 2):
            x[i], x[i + 1] = jnp.maximum(x[i], x[i + 1]), jnp.minimum(x[i], x[i + 1])
    return jnp.stack(x) if x else w


def tridiagonal(A):
    """Diagonal ``a`` (n,) and off-diagonal ``b`` (n - 1,) of a symmetric tridiagonal
    matrix orthogonally similar to symmetric ``A`` (n, n): ``n - 2`` Householder
    reflections ``A <- H A H`` (Golub & Van Loan, Alg. 8.3.1), each as element-wise
    operations and sums over one axis (no matmul, no loop)."""
    n = A.shape[-1]
    S = (A + A.T) / 2
    tiny = jnp.finfo(A.dtype).tiny
    index = np.arange(n)
    for k in range(n - 2):
        x = jnp.where(index > k, S[:, k], 0)  # the column below the diagonal
        x0 = S[k + 1, k]
        sigma2 = jnp.sum(x * x)
        skip = sigma2 <= tiny  # already tridiagonal in this column: no reflection
        norm = jnp.sqrt(jnp.where(skip, 1, sigma2))
        alpha = jnp.where(x0 >= 0, -norm, norm)  # away from x0: no cancellation
        v = jnp.where(index == k + 1, x0 - alpha, x)
        beta = jnp.where(skip, 0, 1 / jnp.where(skip, 1, sigma2 - alpha * x0))  # 2 / v'v
        p = beta * jnp.sum(S * v[None, :], axis=1)
        w = p - (beta / 2 * jnp.sum(p * v)) * v
        S = S - v[:, None] * w[None, :] - w[:, None] * v[None, :]
    return S[index, index], S[index[1:], index[:-1]]


def _bisection_steps(dtype):
    """Halvings that take the Gershgorin interval (at most ~6 |T| wide) below one ulp
    of ``|T|``."""
    return jnp.finfo(dtype).nmant + 4


def tridiagonal_eigvalsh(a, b):
    """Eigenvalues (ascending) of the symmetric tridiagonal matrix with diagonal ``a``
    (n,) and off-diagonal ``b`` (n - 1,), by bisection on Sturm counts, all ``n``
    at once (LAPACK's ``dstebz`` without its early exits): a fixed number of halvings,
    each error within ~1 ulp of ``|T|``, element-wise arithmetic only."""
    n = a.shape[0]
    dtype = a.dtype
    eps = jnp.finfo(dtype).eps
    b2 = b * b
    zero = jnp.zeros((1,), dtype)
    radius = jnp.concatenate([zero, jnp.abs(b)]) + jnp.concatenate([jnp.abs(b), zero])
    lo, hi = jnp.min(a - radius), jnp.max(a + radius)  # Gershgorin
    scale = jnp.maximum(jnp.abs(lo), jnp.abs(hi))
    # A pivot this small counts as negative: a perturbation of T below its resolution.
    pivmin = jnp.maximum(eps * eps * scale, jnp.finfo(dtype).tiny)
    widen = 2 * eps * scale + pivmin
    k = jnp.arange(n)  # lane k finds the k-th smallest eigenvalue

    def halve(_, bounds):
        lo, hi = bounds
        x = (lo + hi) / 2
        count = jnp.zeros((n,), jnp.int32)
        d = None
        for i in range(n):
            d = a[i] - x if i == 0 else a[i] - x - b2[i - 1] / d
            d = jnp.where(jnp.abs(d) < pivmin, -pivmin, d)
            count = count + (d < 0)
        below = count > k  # more than k eigenvalues under x: the k-th is under x
        return jnp.where(below, lo, x), jnp.where(below, x, hi)

    bounds = (jnp.broadcast_to(lo - widen, (n,)), jnp.broadcast_to(hi + widen, (n,)))
    halvings = lambda unroll: (
        lambda *b: jax.lax.fori_loop(0, _bisection_steps(dtype), halve, b, unroll=unroll)
    )
    if BISECTION_UNROLL is None:
        lo, hi = jax.lax.platform_dependent(*bounds, cpu=halvings(False), default=halvings(True))
    else:
        lo, hi = halvings(BISECTION_UNROLL)(*bounds)
    return (lo + hi) / 2


def _eigvalsh_primal(A):
    n = A.shape[-1]
    if n == 1:
        return A.reshape(1)
    return _sort_descending(tridiagonal_eigvalsh(*tridiagonal(A))[::-1])


@jax.custom_jvp
def eigvalsh(A):
    """Eigenvalues of symmetric ``A`` (n, n), descending: Householder tridiagonal
    form, then bisection (:func:`tridiagonal`, :func:`tridiagonal_eigvalsh`).

    Matches ``numpy.linalg.eigvalsh`` to round-off (relative to ``|A|``). The
    derivative is ``dλ_i = v_i^T dA v_i``, as ``jnp.linalg.eigvalsh``'s, with the
    eigenvectors ``v_i`` of :func:`jacobi_eigh` (computed only when differentiated);
    finite at repeated eigenvalues.
    """
    return _eigvalsh_primal(A)


@eigvalsh.defjvp
def _eigvalsh_jvp(primals, tangents):
    (A,), (dA,) = primals, tangents
    w, V = jacobi_eigh(A)
    dA = (dA + dA.T) / 2
    dw = jnp.einsum("ji,jk,ki->i", V, dA, V)  # dλ_i = v_i^T dA v_i
    return _eigvalsh_primal(A), dw[jnp.argsort(-w)]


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
