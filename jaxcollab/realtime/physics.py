"""NumPy float64 twins of the simulation's physics, for the loops on the host (the
loopback robot at 1 kHz, which steps MuJoCo C): the same equations as the JAX versions
(:func:`jaxcollab.sim.base_twist_world`, :func:`jaxcollab.sim.hand_wrench`), which
``tests/test_sim.py`` compares them with."""

from collections.abc import Mapping

import mujoco
import numpy as np


def base_twist_world(q_base, xdot_base):
    """The base's body-frame command (vx, vy, wz) as world rates of (x, y, yaw)."""
    c, s = np.cos(q_base[2]), np.sin(q_base[2])
    vx, vy, wz = xdot_base
    return np.array([c * vx - s * vy, s * vx + c * vy, wz])


def rotation_vector(R):
    """Axis times angle of a rotation matrix (MuJoCo's quaternion routines)."""
    quat, rotvec = np.zeros(4), np.zeros(3)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R, float).ravel())
    mujoco.mju_quat2Vel(rotvec, quat, 1.0)
    return rotvec


def hand_wrench(gains: Mapping, p, R, v, w, p_target, R_target):
    """Spring-damper wrench (f, tau) in the world pulling the TCP toward the target;
    ``gains`` as ``presets.HAND_GAINS`` (stiffness, damping, rot_stiffness, rot_damping)."""
    f = gains["stiffness"] * (p_target - p) - gains["damping"] * v
    tau = gains["rot_stiffness"] * rotation_vector(R_target @ R.T) - gains["rot_damping"] * w
    return f, tau


def wrench_at_com(f, tau, p_site, p_com):
    """A wrench at a site, moved to its body's centre of mass (where ``xfrc_applied`` acts)."""
    return np.concatenate([f, tau + np.cross(p_site - p_com, f)])
