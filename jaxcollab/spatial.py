"""Rotations, frame changes and gradient-safe numerics shared by the controller."""

import jax
import jax.numpy as jnp


def safe_norm(x, axis=-1, keepdims=False):
    """Euclidean norm whose gradient at ``x = 0`` is 0 instead of NaN."""
    sq = jnp.sum(x * x, axis=axis, keepdims=keepdims)
    nonzero = sq > 0
    return jnp.where(nonzero, jnp.sqrt(jnp.where(nonzero, sq, 1)), 0)


def skew(v):
    """Cross-product matrix ``[v]_x`` of a 3-vector."""
    x, y, z = v[0], v[1], v[2]
    o = jnp.zeros_like(x)
    return jnp.stack([jnp.stack([o, -z, y]), jnp.stack([z, o, -x]), jnp.stack([-y, x, o])])


def axis_angle(axis, angle):
    """Rotation matrix of ``angle`` [rad] about the unit ``axis`` (Rodrigues)."""
    K = skew(axis)
    eye = jnp.eye(3, dtype=K.dtype)
    return eye + jnp.sin(angle) * K + (1 - jnp.cos(angle)) * (K @ K)


def rot_z(angle):
    """Rotation about z by ``angle`` [rad]."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    o, i = jnp.zeros_like(c), jnp.ones_like(c)
    return jnp.stack([jnp.stack([c, -s, o]), jnp.stack([s, c, o]), jnp.stack([o, o, i])])


def rotation_vector(R):
    r"""Rotation vector (axis times angle, angle in [0, pi]) of a rotation matrix.

    Computed from the matrix's quaternion (Shepperd's method: take the largest of
    ``w, x, y, z`` first, stable everywhere) as ``2 atan2(|v|, w) v / |v|``, with the
    series ``2 v / w`` near the identity so the value and its gradient are finite at
    ``R = I``.
    """
    m00, m11, m22 = R[0, 0], R[1, 1], R[2, 2]
    tr = m00 + m11 + m22
    # Four candidate quaternions (unnormalized); pick the best conditioned one.
    cands = jnp.stack(
        [
            jnp.stack([1 + tr, R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]),
            jnp.stack(
                [R[2, 1] - R[1, 2], 1 + m00 - m11 - m22, R[0, 1] + R[1, 0], R[0, 2] + R[2, 0]]
            ),
            jnp.stack(
                [R[0, 2] - R[2, 0], R[0, 1] + R[1, 0], 1 - m00 + m11 - m22, R[1, 2] + R[2, 1]]
            ),
            jnp.stack(
                [R[1, 0] - R[0, 1], R[0, 2] + R[2, 0], R[1, 2] + R[2, 1], 1 - m00 - m11 + m22]
            ),
        ]
    )
    i = jnp.argmax(
        jnp.stack([1 + tr, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22])
    )
    quat = cands[i]
    quat = quat / safe_norm(quat)
    quat = jnp.where(quat[0] < 0, -quat, quat)  # w >= 0: angle in [0, pi]
    w, v = quat[0], quat[1:]
    s = safe_norm(v)
    small = s < 1e-6
    # angle / sin(angle / 2) is smooth; near 0 it tends to 2 / w.
    scale = jnp.where(
        small, 2 / jnp.where(small, w, 1), 2 * jnp.arctan2(s, w) / jnp.where(small, 1, s)
    )
    return scale * v


def twist_to_base(R_base_tool, twist_tool):
    """Map a tool-frame twist ``[v, w]`` to the base frame, Eq. (2)."""
    return jnp.concatenate([R_base_tool @ twist_tool[:3], R_base_tool @ twist_tool[3:]])


def cast_floats(tree, dtype):
    """``tree`` with every floating-point leaf cast to ``dtype`` (others untouched)."""
    is_float = lambda x: hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jnp.floating)
    return jax.tree.map(lambda x: x.astype(dtype) if is_float(x) else x, tree)
