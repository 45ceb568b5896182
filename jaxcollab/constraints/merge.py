"""Merging the constraints, Eq. (22)."""

import jax.numpy as jnp


def merge(a_each, how="product"):
    """``a = prod_{c in C} a_c`` per direction (Eq. 22), or the minimum.

    The paper prefers the product: the operator feels each constraint coming.
    ``a_each`` is (k, 6); with no constraints (k = 0) every value is 1.
    """
    if how == "product":
        return jnp.prod(a_each, axis=0)
    return jnp.min(a_each, axis=0, initial=1)
