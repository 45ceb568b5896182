"""Kinematics (Eqs. 19-20) against MuJoCo C on structurally different arms."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import jaxcollab as jc

from helpers import DTYPE, L1, L2, MODELS, PLANAR_2R, tol

# Hinges and slides, several joints in one body, tilted axes, off-origin anchors,
# a joint `ref`, a side branch, a rotated site: everything a loader can get wrong.
TRICKY = """
<mujoco><worldbody>
<body name="base" pos="0.1 0.2 0.7" quat="0.9 0.1 0.2 0.3">
 <joint name="base_x" type="slide" axis="1 0 0"/><joint name="base_y" type="slide" axis="0 1 0"/>
 <joint name="base_yaw" axis="0 0 1" pos="0.1 0 0"/>
 <geom type="box" size=".5 .5 1" mass="10"/>
 <body name="mount" pos="0.5 0 0.3" euler="0 70 20">
  <body name="l1" pos="0 0.1 0" quat="0.7 0.7 0.1 0">
   <joint name="a1" axis="0.3 0.4 0.866" pos="0.05 0 0.02"/><geom size=".05" mass="1"/>
   <body name="l2" pos="0.3 0 0.1" euler="25 0 0">
    <joint name="a2" type="slide" axis="0 1 0" range="-0.3 0.3"/>
    <joint name="a3" axis="1 0 0" pos="0 0.1 0" range="-1 1"/><geom size=".05" mass="1"/>
    <body name="side" pos="0 0 0.2"><joint name="side" axis="1 0 0"/><geom size=".02" mass=".1"/></body>
    <body name="l3" pos="0.2 0.1 0" euler="0 0 40"><joint name="a4" axis="0 0 1" ref="0.3"/>
     <geom size=".05" mass="1"/><site name="tcp" pos="0.1 0.05 0.02" euler="17 11 6"/></body>
   </body></body></body></body>
</worldbody></mujoco>"""

MODELS_UNDER_TEST = {
    "mobile_lwr4": (MODELS / "mobile_lwr4.xml", {}),
    "ur_offset6": (MODELS / "ur_offset6.xml", {}),
    "planar_2r": (PLANAR_2R, dict(base_joints=())),
    "tricky": (TRICKY, {}),
}


def mujoco_reference(m, d, robot, q, q_base):
    """TCP pose and Jacobian from mj_kinematics/mj_comPos/mj_jacSite, re-expressed in B."""
    jid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)
    arm = [jid(n) for n in robot.joint_names]
    base = [jid(n) for n in robot.base_joint_names]
    d.qpos[:] = m.qpos0
    d.qpos[m.jnt_qposadr[arm]] = q
    d.qpos[m.jnt_qposadr[base]] = q_base
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, robot.tcp_site)
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jacp, jacr, site)
    b = m.jnt_bodyid[base[-1]] if base else 0
    R_wb, p_wb = d.xmat[b].reshape(3, 3), d.xpos[b]
    p = R_wb.T @ (d.site_xpos[site] - p_wb)
    R = R_wb.T @ d.site_xmat[site].reshape(3, 3)
    J = np.vstack([R_wb.T @ jacp, R_wb.T @ jacr])[:, m.jnt_dofadr[arm]]
    return p, R, J, p_wb, R_wb


@pytest.mark.parametrize("name", sorted(MODELS_UNDER_TEST))
def test_matches_mujoco_c(name):
    mjcf, kw = MODELS_UNDER_TEST[name]
    robot = jc.load_robot(mjcf, **kw)
    m = (
        mujoco.MjModel.from_xml_path(str(mjcf))
        if not str(mjcf).lstrip().startswith("<")
        else mujoco.MjModel.from_xml_string(mjcf)
    )
    d = mujoco.MjData(m)
    fk = jax.jit(jc.kinematics.forward)
    base = jax.jit(jc.base_pose)
    rng = np.random.default_rng(0)
    lo = np.where(robot.limited > 0, robot.q_lo, -np.pi)
    hi = np.where(robot.limited > 0, robot.q_hi, np.pi)
    worst = 0.0
    for _ in range(100):
        q = rng.uniform(lo, hi)
        q_base = rng.uniform(-2, 2, len(robot.base_joint_names))
        p, R, J, p_wb, R_wb = mujoco_reference(m, d, robot, q, q_base)
        kin = fk(robot, jnp.asarray(q, DTYPE))
        assert kin.J.dtype == DTYPE
        np.testing.assert_allclose(kin.p, p, **tol(f32=2e-5))
        np.testing.assert_allclose(kin.R, R, **tol(f32=2e-5))
        np.testing.assert_allclose(kin.J, J, **tol(f32=2e-5))
        p2, R2 = base(robot, jnp.asarray(q_base, DTYPE))
        np.testing.assert_allclose(p2, p_wb, **tol(f32=2e-5))
        np.testing.assert_allclose(R2, R_wb, **tol(f32=2e-5))
        worst = max(worst, np.abs(kin.J - J).max())
    assert worst < tol()["atol"]


@pytest.mark.parametrize("name", sorted(MODELS_UNDER_TEST))
def test_tcp_twist_matches_mujoco_c(name):
    """The TCP's world twist from joint and base rates (what the simulated hand's
    damper feels) equals MuJoCo C's site velocity (mj_objectVelocity, world axes)."""
    mjcf, kw = MODELS_UNDER_TEST[name]
    robot = jc.load_robot(mjcf, **kw)
    text = str(mjcf).lstrip().startswith("<")
    m = mujoco.MjModel.from_xml_string(mjcf) if text else mujoco.MjModel.from_xml_path(str(mjcf))
    d = mujoco.MjData(m)
    jid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)
    arm, base = [jid(n) for n in robot.joint_names], [jid(n) for n in robot.base_joint_names]
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, robot.tcp_site)
    twist = jax.jit(jc.kinematics.tcp_twist_world)
    rng = np.random.default_rng(1)
    for _ in range(20):
        q, q_base = rng.uniform(-1, 1, robot.nj), rng.uniform(-2, 2, len(base))
        qdot, q_base_dot = rng.normal(size=robot.nj), rng.normal(size=len(base))
        d.qpos[:], d.qvel[:] = m.qpos0, 0
        d.qpos[m.jnt_qposadr[arm]], d.qvel[m.jnt_dofadr[arm]] = q, qdot
        d.qpos[m.jnt_qposadr[base]], d.qvel[m.jnt_dofadr[base]] = q_base, q_base_dot
        mujoco.mj_forward(m, d)
        ref = np.zeros(6)  # (angular, linear) at the site, world axes
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, site, ref, 0)
        args = (jnp.asarray(x, DTYPE) for x in (q, q_base, qdot, q_base_dot))
        got = twist(robot, *args)
        np.testing.assert_allclose(got, np.r_[ref[3:], ref[:3]], **tol(f32=5e-5))


def test_planar_2r_closed_forms():
    robot = jc.load_robot(PLANAR_2R, base_joints=())
    for q1, q2 in [(0.3, 0.0), (0.1, 0.7), (-1.0, 2.5), (0.5, -np.pi / 2)]:
        q = jnp.asarray([q1, q2], DTYPE)
        p, _ = jc.tcp_pose(robot, q)
        np.testing.assert_allclose(
            p,
            [L1 * np.cos(q1) + L2 * np.cos(q1 + q2), L1 * np.sin(q1) + L2 * np.sin(q1 + q2), 0],
            **tol(f32=1e-6),
        )
        J = jc.tcp_jacobian(robot, q)
        # The linear planar block has Yoshikawa's closed form l1 l2 |sin q2| ...
        np.testing.assert_allclose(
            abs(np.linalg.det(np.asarray(J[:2], float))), L1 * L2 * abs(np.sin(q2)), atol=1e-6
        )
        # ... and the full 6x2 J adds the wz row [1, 1]: det(J^T J) = (l1 l2 s2)^2 + l1^2.
        mu = jc.constraints.manipulability.yoshikawa(jnp.linalg.svd(J, compute_uv=False))
        np.testing.assert_allclose(
            mu, np.sqrt((L1 * L2 * np.sin(q2)) ** 2 + L1**2), **tol(f32=1e-5)
        )
