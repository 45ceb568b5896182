"""Angular deviation from the reference orientation, Eq. (17)."""

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxcollab import spatial
from jaxcollab.bounds import Bound, group, leaf
from jaxcollab.constraints.context import Constraint, Context
from jaxcollab.interpolation import quintic


class Measure(NamedTuple):
    dtheta: jax.Array  # (3,) |deviation| from θ* about x, y, z of B [rad]


def deviation(R_base_tool, R_base_ref):
    """``Δθ_i = |θ*_i - θ_i|`` as the components of the rotation vector of ``R R*^T``.

    The rotation vector (in B) does not wrap or depend on an Euler convention
    (docs/method.md §6). Where a component is 0, ``|·|`` passes its subgradient 0.
    """
    return jnp.abs(spatial.rotation_vector(R_base_tool @ R_base_ref.T))


@dataclasses.dataclass(frozen=True)
class Angular(Constraint):
    """``(1, 1, 1, f(Δθ_x, th, max, 1, 0), f(Δθ_y, ...), f(Δθ_z, ...))``, Eq. (17)."""

    name = "angular"
    labels = {"dtheta_z": "Δθz [rad]"}
    thresholds = ("dtheta_th", "dtheta_max")

    @group
    class Params:
        dtheta_th: jax.Array = leaf(
            0.5, Bound(low=0.0, low_closed=True), unit="rad", doc="Δθ where a = 1", symbol="Δθ_th"
        )
        dtheta_max: jax.Array = leaf(
            1.0,
            Bound(above="dtheta_th", order_source="Eq. 17"),
            unit="rad",
            doc="Δθ where the arm stops rotating (a = 0)",
            symbol="Δθ_max",
        )

    def measure(self, ctx: Context, p) -> Measure:
        return Measure(dtheta=deviation(ctx.R, ctx.R_ref))  # Eq. (17)

    def values(self, p, meas: Measure):
        a = quintic(meas.dtheta, p.dtheta_th, p.dtheta_max, 1, 0)
        return jnp.concatenate([jnp.ones(3, a.dtype), a])

    def order(self, p, meas: Measure, a):
        """``a``, or where it is 0 how far ``Δθ`` is past ``Δθ_max`` (<= 0)."""
        past = jnp.concatenate([jnp.zeros(3, a.dtype), meas.dtheta]) - p.dtheta_max
        return jnp.where(a > 0, a, -jnp.maximum(past, 0))

    def series(self, diag):
        return {"dtheta_z": diag["dtheta"][:, 2]}
