"""Distance to singularities, Eq. (11)."""

import jax.numpy as jnp

from jaxcollab.interpolation import quintic
from jaxcollab.params import DlsParams


def measure(p: DlsParams, lambda2):
    """``s = 1 - λ²/λ̄²``: 1 away from singularities, ``(σm/ε)²`` below ``ε``."""
    return 1 - lambda2 / p.lambda_max**2


def values(s):
    """``a_s = f(s, 0, 1, 0, 1)`` for all six directions, Eq. (11)."""
    return jnp.broadcast_to(quintic(s, 0, 1, 0, 1), (6,))
