"""TCP pose and geometric Jacobian in the base frame, Eqs. (19)-(20), in pure JAX."""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxcollab import spatial
from jaxcollab.robot import Chain, Robot


class Kinematics(NamedTuple):
    """The arm's TCP in the base frame B."""

    p: jax.Array  # (3,) p_base_tcp [m]
    R: jax.Array  # (3, 3) R_base_tcp
    J: jax.Array  # (6, nj) geometric Jacobian, linear rows first, in B


def chain_frames(chain: Chain, q):
    """Pose of the chain's end and each joint's anchor and axis, in the root frame.

    Returns:
        ``(p_end, R_end, anchors (n, 3), axes (n, 3))``.
    """
    dtype = jnp.result_type(q, float)
    R_fixed = jnp.asarray(chain.R_fixed, dtype)
    p_fixed = jnp.asarray(chain.p_fixed, dtype)
    axis = jnp.asarray(chain.axis, dtype)
    dq = q - jnp.asarray(chain.qpos0, dtype)
    R, p = jnp.eye(3, dtype=dtype), jnp.zeros(3, dtype)
    anchors, axes = [], []
    for i, slide in enumerate(chain.slide):  # static unroll: chains are short
        p = p + R @ p_fixed[i]
        R = R @ R_fixed[i]
        axes.append(R @ axis[i])
        anchors.append(p)
        if slide:
            p = p + axes[-1] * dq[i]
        else:
            R = R @ spatial.axis_angle(axis[i], dq[i])
    p = p + R @ p_fixed[-1]
    R = R @ R_fixed[-1]
    stack = lambda xs: jnp.stack(xs) if xs else jnp.zeros((0, 3), dtype)
    return p, R, stack(anchors), stack(axes)


def forward(robot: Robot, q) -> Kinematics:
    """TCP pose and 6×nj geometric Jacobian at arm joints ``q``, in B (Eqs. 19-20)."""
    assert q.shape == (robot.nj,), (q.shape, robot.nj)
    p, R, anchors, axes = chain_frames(robot.arm, q)
    slide = jnp.asarray(robot.arm.slide)[:, None]
    lin = jnp.where(slide, axes, jnp.cross(axes, p[None, :] - anchors))
    ang = jnp.where(slide, 0, axes)
    return Kinematics(p=p, R=R, J=jnp.concatenate([lin, ang], axis=1).T)


def tcp_pose(robot: Robot, q):
    """TCP position [m] and rotation matrix in the base frame: ``(p, R)``."""
    p, R, _, _ = chain_frames(robot.arm, q)
    return p, R


def tcp_jacobian(robot: Robot, q):
    """The TCP's 6×nj geometric Jacobian in the base frame (linear rows first)."""
    return forward(robot, q).J


def base_pose(robot: Robot, q_base):
    """World pose ``(p_world_base, R_world_base)`` of B for base joints ``q_base``."""
    p, R, _, _ = chain_frames(robot.base, q_base)
    return p, R


def tcp_pose_world(robot: Robot, q, q_base):
    """TCP position [m] and rotation in the world: ``(p_world_tcp, R_world_tcp)``.

    The base pose composed with the arm's: ``p_wb + R_wb p_bt`` and ``R_wb R_bt``.
    """
    p_world_base, R_world_base = base_pose(robot, q_base)
    p_base_tcp, R_base_tcp = tcp_pose(robot, q)
    return p_world_base + R_world_base @ p_base_tcp, R_world_base @ R_base_tcp


def tcp_twist_world(robot: Robot, q, q_base, qdot, q_base_dot):
    """The TCP's world twist ``(v, w)`` (6,) under joint rates ``qdot`` and base pose
    rates ``q_base_dot`` (x, y, yaw in the world), by forward-mode differentiation of
    :func:`tcp_pose_world`: no difference of positions, so no cancellation."""
    (_, R), (v, R_dot) = jax.jvp(
        lambda a, b: tcp_pose_world(robot, a, b), (q, q_base), (qdot, q_base_dot)
    )
    W = R_dot @ R.T  # skew(w)
    return jnp.concatenate(
        [v, 0.5 * jnp.stack([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]])]
    )
