"""Angular deviation from the reference orientation, Eq. (17)."""

import jax.numpy as jnp

from jaxcollab import spatial
from jaxcollab.interpolation import quintic
from jaxcollab.params import AngularParams


def deviation(R_base_tool, R_base_ref):
    """``Δθ_i = |θ*_i - θ_i|`` as the components of the rotation vector of ``R R*^T``.

    The rotation vector (in B) does not wrap or depend on an Euler convention
    (docs/method.md §6). Where a component is 0, ``|·|`` passes its subgradient 0.
    """
    return jnp.abs(spatial.rotation_vector(R_base_tool @ R_base_ref.T))


def values(p: AngularParams, dtheta):
    """``(1, 1, 1, f(Δθ_x, th, max, 1, 0), f(Δθ_y, ...), f(Δθ_z, ...))``, Eq. (17)."""
    a = quintic(dtheta, p.dtheta_th, p.dtheta_max, 1, 0)
    return jnp.concatenate([jnp.ones(3, a.dtype), a])
