"""Distance to singularities, Eq. (11)."""

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxcollab.bounds import group
from jaxcollab.constraints.context import Constraint, Context
from jaxcollab.interpolation import quintic


class Measure(NamedTuple):
    s: jax.Array  # () distance to singularity, 1 away from it, 0 at sigma_m = 0
    sigma_m: jax.Array  # () smallest singular value of J, Eq. (9)
    lambda2: jax.Array  # () DLS damping λ², Eq. (9)


def distance_to_singularity(lambda2, lambda_max):
    """``s = 1 - λ²/λ̄²``: 1 away from singularities, ``(σm/ε)²`` below ``ε``."""
    return 1 - lambda2 / lambda_max**2


@dataclasses.dataclass(frozen=True)
class Singularity(Constraint):
    """``a_s = f(s, 0, 1, 0, 1)`` in every direction, Eq. (11); its thresholds are the
    DLS's ``ε`` and ``λ̄`` (core parameters, Eq. 9), so it has no leaves of its own."""

    name = "singularity"
    labels = {"sigma_m": "σm [-]", "lambda": "λ [-]"}
    thresholds = ("eps",)

    @group
    class Params:
        pass

    def measure(self, ctx: Context, p) -> Measure:
        s = distance_to_singularity(ctx.lambda2, ctx.params.dls.lambda_max)  # Eq. (11)
        return Measure(s=s, sigma_m=ctx.sigma[-1], lambda2=ctx.lambda2)

    def values(self, p, meas: Measure):
        return jnp.broadcast_to(quintic(meas.s, 0, 1, 0, 1), (6,))

    def order(self, p, meas: Measure, a):
        """``a`` itself: it is 0 only at ``σm = 0``, where no virtual arm gets out."""
        return a

    def diagnostics(self, meas: Measure):
        lam = jnp.sqrt(jnp.maximum(meas.lambda2, 0))
        return {"s": meas.s, "sigma_m": meas.sigma_m, "lambda": lam}
