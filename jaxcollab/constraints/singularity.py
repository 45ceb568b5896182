"""Distance to singularities, Eq. (11)."""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxcollab.constraints.context import Context
from jaxcollab.interpolation import quintic
from jaxcollab.params import ControllerParams, DlsParams

NAME = "singularity"


class Measure(NamedTuple):
    s: jax.Array  # () distance to singularity, 1 away from it, 0 at sigma_m = 0


def distance_to_singularity(p: DlsParams, lambda2):
    """``s = 1 - λ²/λ̄²``: 1 away from singularities, ``(σm/ε)²`` below ``ε``."""
    return 1 - lambda2 / p.lambda_max**2


def measure(ctx: Context) -> Measure:
    return Measure(s=distance_to_singularity(ctx.params.dls, ctx.lambda2))  # Eq. (11)


def values(params: ControllerParams, meas: Measure):
    """``a_s = f(s, 0, 1, 0, 1)`` for all six directions, Eq. (11)."""
    return jnp.broadcast_to(quintic(meas.s, 0, 1, 0, 1), (6,))


def order(params: ControllerParams, meas: Measure, a):
    """``a`` itself: it is 0 only at ``σm = 0``, where no virtual arm gets out."""
    return a
