"""Distance to objects, Algorithm 1 and Eq. (16)."""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxcollab import geometry
from jaxcollab.constraints.context import Context
from jaxcollab.interpolation import quintic
from jaxcollab.params import ControllerParams, DistanceParams

NAME = "distance"


class Measure(NamedTuple):
    contacts: geometry.Contact  # closest points, TCP sphere to each object (n,)
    d_axes: jax.Array  # (n, 3) per-axis d_i^k of Algorithm 1
    depth: jax.Array  # (n, 3) how far a locked axis is past d_min (<= 0)


def to_base(objects, R_world_base, p_world_base):
    """Express world-attached objects in B (base-attached ones are returned as is)."""
    R_base_world = R_world_base.T
    p_base_world = -R_base_world @ p_world_base
    return tuple(
        o.transformed(R_base_world, p_base_world, frame="base") if o.frame == "world" else o
        for o in objects
    )


def contacts(objects, p_base_tcp, radius) -> geometry.Contact:
    """Closest points between the TCP sphere and each object, stacked on axis 0."""
    dtype = p_base_tcp.dtype
    if not objects:
        z = jnp.zeros((0, 3), dtype)
        return geometry.Contact(p_obj=z, p_sphere=z, distance=jnp.zeros(0, dtype), normal=z)
    each = [geometry.closest_points(o, p_base_tcp, radius) for o in objects]
    return jax.tree.map(lambda *xs: jnp.stack(xs), *each)


def axis_values(p: DistanceParams, c: geometry.Contact, mode="paper"):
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


def measure(ctx: Context) -> Measure:
    p = ctx.params.distance
    c = contacts(ctx.objects, ctx.p, p.radius)
    d_axes, depth = axis_values(p, c, ctx.axis_distance)
    return Measure(contacts=c, d_axes=d_axes, depth=depth)


def values(params: ControllerParams, meas: Measure):
    """``a_d,v_i = prod_k d_i^k`` on the linear directions, 1 on the angular, Eq. (16)."""
    a = jnp.prod(meas.d_axes, axis=0)
    return jnp.concatenate([a, jnp.ones(3, a.dtype)])


def order(params: ControllerParams, meas: Measure, a):
    """Eq. (21)'s comparison value: ``a``, or where it is 0 the summed depth (<= 0)."""
    lin = jnp.where(a[:3] > 0, a[:3], jnp.sum(meas.depth, axis=0))
    return jnp.concatenate([lin, a[3:]])
