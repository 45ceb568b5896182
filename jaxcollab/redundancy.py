"""Whole-body split of the twist between arm and base, Eqs. (3)-(6)."""

import jax.numpy as jnp

from jaxcollab import spatial

SHARED = (0, 1, 5)  # vx, vy, wz: the directions the planar base can produce, Eq. (6)


def selection(a_merged):
    """Diagonal of ``A`` (Eq. 6): the merged values on vx, vy, wz, 1 elsewhere."""
    mask = jnp.zeros(6, bool).at[jnp.array(SHARED)].set(True)
    return jnp.where(mask, a_merged, 1)


def split(a, xdot, p_base_tcp, *, compensate_base_rotation=False):
    """Arm and base shares of ``xdot``, Eqs. (3)-(4).

    Args:
        a: diagonal of ``A`` (6,).
        xdot: TCP twist in B (6,).
        p_base_tcp: TCP position in B [m], for the base-rotation compensation.
        compensate_base_rotation: subtract ``wz ẑ × r`` from the base's linear
            command, so base rotation does not move the TCP (docs/method.md §3 extension).

    Returns:
        ``(xdot_arm (6,), xdot_base (3,))`` with ``xdot_base = (vx, vy, wz)`` the
        base's body-frame twist.
    """
    xdot_arm = a * xdot
    base = ((1 - a) * xdot)[jnp.array(SHARED)]
    if compensate_base_rotation:
        wz = base[2]
        base = base + jnp.stack([wz * p_base_tcp[1], -wz * p_base_tcp[0], jnp.zeros_like(wz)])
    return xdot_arm, base


def scale_base_to_limits(xdot_base, base_vel_max):
    """Scale the base twist (vx, vy, wz) uniformly to its limits.

    The x and y limits belong to actuators along the world axes, so the planar speed
    ``|(vx, vy)|`` is held to the smaller of the two (safe at any heading).
    """
    v = jnp.stack([spatial.safe_norm(xdot_base[:2]), xdot_base[2]])
    _, scale = scale_to_limits(
        v, jnp.stack([jnp.minimum(base_vel_max[0], base_vel_max[1]), base_vel_max[2]])
    )
    return xdot_base * scale, scale


def scale_to_limits(v, v_max):
    """Scale ``v`` uniformly (direction kept) so that ``|v_i| <= v_max_i`` (> 0).

    Written as ``1 / max(1, max_i |v_i| / v_max_i)`` so that no tiny ``|v_i|`` is ever
    a divisor (its derivative would overflow in float32).

    Returns:
        ``(scaled v, scale)`` with ``scale`` in (0, 1]; 1 when within limits.
    """
    scale = 1 / jnp.maximum(1, jnp.max(jnp.abs(v) / v_max, initial=0))
    return v * scale, scale
