"""The bundled MJCF models load in MuJoCo and MJX and simulate stably at 1 ms."""

import jax
import mujoco
import numpy as np
import pytest

import jaxcollab as jc
from jaxcollab.sim._mjx import mjx

from helpers import MODELS


@pytest.mark.parametrize("name", ["mobile_lwr4.xml", "ur_offset6.xml"])
def test_holds_still_and_tracks_velocity_commands(name):
    m = mujoco.MjModel.from_xml_path(str(MODELS / name))
    assert m.opt.timestep == 0.001 and m.nu == m.nv
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home"))
    q_home = d.qpos.copy()
    for _ in range(1000):  # 1 s, zero velocity commands
        mujoco.mj_step(m, d)
    assert np.all(np.isfinite(d.qpos)) and np.abs(d.qpos - q_home).max() < 1e-3
    robot = jc.load_robot(m)
    names = robot.base_joint_names + robot.joint_names  # not the UR's gripper fingers
    dofs = [m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in names]
    d.ctrl[:] = 0.1  # every joint at 0.1 rad/s or m/s
    for _ in range(300):
        mujoco.mj_step(m, d)
    np.testing.assert_allclose(d.qvel[dofs], 0.1, rtol=0.02)


def test_lwr4_in_mjx_matches_mujoco_c():
    m = mujoco.MjModel.from_xml_path(str(MODELS / "mobile_lwr4.xml"))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.ctrl[:] = np.linspace(-0.1, 0.1, m.nu)
    with jax.numpy_rank_promotion("allow"):  # MJX's own code relies on rank promotion
        mx = mjx.put_model(m)
        dx = mjx.put_data(m, d)
        step = jax.jit(lambda dx: mjx.step(mx, dx))
        for _ in range(50):
            dx = step(dx)
            mujoco.mj_step(m, d)
    np.testing.assert_allclose(dx.qpos, d.qpos, atol=1e-5)


def test_lwr4_is_the_paper_robot():
    robot = jc.load_robot(MODELS / "mobile_lwr4.xml")
    assert robot.joint_names == tuple(f"j{i}" for i in range(1, 8))
    deg = np.rad2deg(np.asarray(robot.q_hi))
    np.testing.assert_allclose(deg, [170, 120, 170, 120, 170, 120, 170], atol=1e-9)
    np.testing.assert_allclose(
        np.rad2deg(np.asarray(robot.qdot_max)), [110, 110, 128, 128, 204, 184, 184], atol=1e-3
    )
    (box,) = robot.objects
    np.testing.assert_allclose(box.half_size, [0.5, 0.5, 1.0])
    np.testing.assert_allclose(box.center, 0, atol=1e-12)
    # In the home pose the TCP sphere is clear of the base body by more than d_th.
    params = jc.ControllerParams.paper()
    state = jc.init(robot, params, robot.q_home)
    inputs = jc.ControllerInputs.create(robot.q_home)
    _, out = jc.step(robot, params, state, inputs, jc.ControllerConfig())
    d = out.diag.measures
    assert float(d["distance"]["distance"][0]) > float(params.distance.d_th)
    assert float(out.diag.sigma_m) > 0.2 and float(d["manipulability"]["m"]) > float(
        params.manipulability.m_th
    )


@pytest.mark.once  # an import-time flag in a subprocess: dtype-independent
def test_import_turns_off_cpu_fusion_emitters():
    """Importing jaxcollab first sets the XLA flag that keeps MJX fast on CPU."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    code = "import os, jaxcollab, jax; print(os.environ['XLA_FLAGS'])"
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    assert "--xla_cpu_use_fusion_emitters=false" in out.stdout
    env["XLA_FLAGS"] = "--xla_cpu_use_fusion_emitters=true"
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "--xla_cpu_use_fusion_emitters=true", "a user's choice stays"
