"""Joint-limit-weighted manipulability, Eqs. (12)-(15)."""

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxcollab.bounds import Bound, group, leaf
from jaxcollab.constraints.context import Constraint, Context
from jaxcollab.interpolation import quintic


class Measure(NamedTuple):
    mu: jax.Array  # () Yoshikawa manipulability, Eq. (12)
    beta: jax.Array  # () joint-limit penalty in [0, 1], Eq. (13)
    m: jax.Array  # () the weighted measure, Eq. (14)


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


def weighted(alpha, mu, beta):
    """``m = [β α + (1 - α)] μ``, Eq. (14)."""
    return (beta * alpha + (1 - alpha)) * mu


@dataclasses.dataclass(frozen=True)
class Manipulability(Constraint):
    """``a_m = f(m, m_min, m_th, 0, 1)`` in every direction, Eq. (15)."""

    name = "manipulability"
    labels = {"m": "m [-]"}
    thresholds = ("m_th", "m_min")

    @group
    class Params:
        m_min: jax.Array = leaf(0.02, Bound(low=0.0, low_closed=True), doc="m where a = 0")
        m_th: jax.Array = leaf(
            0.04, Bound(above="m_min", order_source="Eq. 15"), doc="m where a = 1"
        )
        alpha: jax.Array = leaf(
            0.2,
            Bound(low=0.0, high=1.0, low_closed=True, source="Eq. 14"),
            doc="weight of the joint-limit penalty β(q)",
        )

    def measure(self, ctx: Context, p) -> Measure:
        mu = yoshikawa(ctx.sigma)
        r = ctx.robot
        beta = joint_limit_penalty(ctx.q, r.q_lo, r.q_hi, r.limited)
        return Measure(mu=mu, beta=beta, m=weighted(p.alpha, mu, beta))

    def values(self, p, meas: Measure):
        return jnp.broadcast_to(quintic(meas.m, p.m_min, p.m_th, 0, 1), (6,))

    def order(self, p, meas: Measure, a):
        """``a``, or where it is 0 how far ``m`` is below ``m_min`` (<= 0)."""
        return jnp.where(a > 0, a, jnp.minimum(meas.m - p.m_min, 0))
