"""Distance to objects, Algorithm 1 and Eq. (16)."""

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollab import geometry
from jaxcollab.bounds import Bound, group, leaf
from jaxcollab.constraints.context import Constraint, Context
from jaxcollab.interpolation import quintic


class Measure(NamedTuple):
    contacts: geometry.Contact  # closest points, TCP sphere to each object (n,)
    d_axes: jax.Array  # (n, 3) per-axis d_i^k of Algorithm 1
    depth: jax.Array  # (n, 3) how far a locked axis is past d_min (<= 0)


def axis_values(p, c: geometry.Contact, mode="paper"):
    r"""Per-axis ``d_i^k`` of Algorithm 1 for every object, and their depths: (n, 3) each.

    ``paper``: ``f(|Δp_i|, d_min, d_th, 0, 1)``, 1 where ``|Δp_i| <= axis_tol``.
    ``ray``: ``f(|Δp|²/|Δp_i|, ...)``, the distance to the object along axis ``i``;
    continuous, it tends to 1 as the axis turns perpendicular to the object.
    A touching or penetrating sphere (distance <= 0) constrains fully (0) every axis
    its normal touches (``|n_i| > axis_tol``). The tolerance never drops below the
    dtype's round-off. Comparisons pass no gradient to ``axis_tol``. The depth is how
    far a locked axis is past ``d_min`` (0 where not locked).
    """
    dp = c.p_obj - c.p_sphere
    adp = jnp.abs(dp)
    # Round-off (from frame changes of metre-sized numbers) must not count as |dp_i| > 0:
    # in float32 it reaches ~1e-8 m, above the default axis_tol.
    roundoff = 64 * jnp.finfo(dp.dtype).eps
    tol = jnp.maximum(
        p.axis_tol, roundoff * (1 + jnp.max(jnp.abs(c.p_obj), axis=-1, keepdims=True))
    )
    free = adp <= tol
    if mode == "paper":
        dist = adp
    else:
        dist = jnp.sum(dp * dp, axis=-1, keepdims=True) / jnp.where(free, 1, adp)
    d = jnp.where(free, 1, quintic(dist, p.d_min, p.d_th, 0, 1))
    touched = jnp.where(jnp.abs(c.normal) > jnp.maximum(p.axis_tol, roundoff), 0, 1).astype(d.dtype)
    contact = c.distance[:, None] <= 0
    # How far past d_min each constrained axis is (<= 0): orders locked states (Eq. 21).
    depth = jnp.where(
        contact,
        jnp.where(touched == 0, c.distance[:, None] - p.d_min, 0),
        jnp.where(free, 0, jnp.minimum(dist - p.d_min, 0)),
    )
    return jnp.where(contact, touched, d), depth


@group
class DistanceParams:
    """The TCP sphere and the distances of Algorithm 1."""

    d_min: jax.Array = leaf(
        0.001,
        Bound(low=0.0, source="Alg. 1", note="so that |dp_i| = 0 means 'unconstrained'"),
        unit="m",
        doc="distance where the axis locks (a = 0)",
    )
    d_th: jax.Array = leaf(
        0.05,
        Bound(above="d_min", order_source="Eq. 16"),
        unit="m",
        doc="distance where the base starts taking over (a = 1)",
    )
    radius: jax.Array = leaf(
        0.15, Bound(low=0.0, low_closed=True), unit="m", doc="the TCP sphere (Sec. IV-A3)"
    )
    axis_tol: jax.Array = leaf(
        1e-9,
        Bound(low=0.0, low_closed=True),
        unit="m",
        doc="|dp_i| <= axis_tol counts as 'axis unconstrained'",
    )

    def tcp_sphere(self):
        """``(radius, d_min)``: the hook ``ControllerConfig.object_limits`` reads (the
        safety's object bound stops this sphere at ``d_min``, docs/safety.md)."""
        return self.radius, self.d_min


@dataclasses.dataclass(frozen=True)
class Distance(Constraint):
    """``a_d,v_i = prod_k d_i^k`` on the linear directions, 1 on the angular, Eq. (16)."""

    name = "distance"
    labels = {"dx": "dx [m]"}
    thresholds = ("d_th", "d_min")
    Params = DistanceParams

    def measure(self, ctx: Context, p) -> Measure:
        c = geometry.contacts(ctx.objects, ctx.p, p.radius)
        d_axes, depth = axis_values(p, c, ctx.axis_distance)
        return Measure(contacts=c, d_axes=d_axes, depth=depth)

    def values(self, p, meas: Measure):
        a = jnp.prod(meas.d_axes, axis=0)
        return jnp.concatenate([a, jnp.ones(3, a.dtype)])

    def order(self, p, meas: Measure, a):
        """Eq. (21)'s comparison value: ``a``, or where it is 0 the summed depth (<= 0)."""
        lin = jnp.where(a[:3] > 0, a[:3], jnp.sum(meas.depth, axis=0))
        return jnp.concatenate([lin, a[3:]])

    def diagnostics(self, meas: Measure):
        c = meas.contacts
        return dict(p_obj=c.p_obj, p_sphere=c.p_sphere, distance=c.distance, d_axes=meas.d_axes)

    def series(self, diag):
        """Fig. 4's dx: |Δp_x| between the TCP sphere and the base body (object 0) [m]."""
        return {"dx": np.abs(diag["p_obj"][:, 0, 0] - diag["p_sphere"][:, 0, 0])}
