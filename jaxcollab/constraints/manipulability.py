"""Joint-limit-weighted manipulability, Eqs. (12)-(15)."""

import jax.numpy as jnp

from jaxcollab.interpolation import quintic
from jaxcollab.params import ManipulabilityParams


def yoshikawa(sigmas):
    """``μ = sqrt(det(J J^T)) = prod σ_i``, Eq. (12), from the singular values."""
    return jnp.prod(sigmas)


def joint_limit_penalty(q, q_lo, q_hi, limited):
    """``β(q) = prod_i [1 - ((2 q_i - (q+ + q-)) / (q+ - q-))²]`` in [0, 1], Eq. (13).

    Each factor is clipped at 0 (a joint beyond its limit gives 0, not a negative
    value); unlimited joints (``limited = 0``) contribute 1.
    """
    u = (2 * q - (q_hi + q_lo)) / (q_hi - q_lo)
    factor = jnp.maximum(1 - u**2, 0)
    return jnp.prod(jnp.where(limited > 0, factor, 1))


def measure(p: ManipulabilityParams, mu, beta):
    """``m = [β α + (1 - α)] μ``, Eq. (14)."""
    return (beta * p.alpha + (1 - p.alpha)) * mu


def values(p: ManipulabilityParams, m):
    """``a_m = f(m, m_min, m_th, 0, 1)`` for all six directions, Eq. (15)."""
    return jnp.broadcast_to(quintic(m, p.m_min, p.m_th, 0, 1), (6,))
