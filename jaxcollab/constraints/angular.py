"""Angular deviation from the reference orientation, Eq. (17)."""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxcollab import spatial
from jaxcollab.constraints.context import Context
from jaxcollab.interpolation import quintic
from jaxcollab.params import ControllerParams

NAME = "angular"


class Measure(NamedTuple):
    dtheta: jax.Array  # (3,) |deviation| from θ* about x, y, z of B [rad]


def deviation(R_base_tool, R_base_ref):
    """``Δθ_i = |θ*_i - θ_i|`` as the components of the rotation vector of ``R R*^T``.

    The rotation vector (in B) does not wrap or depend on an Euler convention
    (docs/method.md §6). Where a component is 0, ``|·|`` passes its subgradient 0.
    """
    return jnp.abs(spatial.rotation_vector(R_base_tool @ R_base_ref.T))


def measure(ctx: Context) -> Measure:
    return Measure(dtheta=deviation(ctx.R, ctx.R_ref))  # Eq. (17)


def values(params: ControllerParams, meas: Measure):
    """``(1, 1, 1, f(Δθ_x, th, max, 1, 0), f(Δθ_y, ...), f(Δθ_z, ...))``, Eq. (17)."""
    p = params.angular
    a = quintic(meas.dtheta, p.dtheta_th, p.dtheta_max, 1, 0)
    return jnp.concatenate([jnp.ones(3, a.dtype), a])


def order(params: ControllerParams, meas: Measure, a):
    """``a``, or where it is 0 how far ``Δθ`` is past ``Δθ_max`` (<= 0)."""
    past = jnp.concatenate([jnp.zeros(3, a.dtype), meas.dtheta]) - params.angular.dtheta_max
    return jnp.where(a > 0, a, -jnp.maximum(past, 0))
