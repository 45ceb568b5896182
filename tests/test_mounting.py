"""Any arm on the base (mounting.py): MuJoCo C kinematics, errors at the boundary, and
an arm the project was not written for running the Sec. IV-C operator experiment."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import jaxcollab as jc
from jaxcollab.studies import experiments
from jaxcollab.tools import mounting

from helpers import DTYPE, MODELS, tol
from test_kinematics import mujoco_reference

ARMS = MODELS / "arms"
# Two bare arms of different structure, as a user brings them, and their mounts.
MOUNTS = {
    # 6R offset wrist (UR10-like) on the top face of a 0.8 m cube.
    "offset6": dict(
        arm=ARMS / "offset6.xml",
        pos=(0.3, 0, 0.4),
        quat=(1, 0, 0, 0),
        tcp_site="attachment_site",
        base_size=(0.4, 0.4, 0.4),
        home=dict(shoulder_lift=-1.2, elbow=1.8, wrist_1=-2.17, wrist_2=-1.5708),
    ),
    # 7R with an offset elbow (Panda-like) and a two-finger tool, on a lower box.
    "panda7": dict(
        arm=ARMS / "panda7.xml",
        pos=(0.2, 0, 0.35),
        quat=(1, 0, 0, 0),
        tool=ARMS / "gripper.xml",
        flange_site="flange",
        base_size=(0.35, 0.3, 0.35),
        home=(0, -0.5, 0, -2.4, 0, 2.25, 0.785),
    ),
}


def mounted(name, **overrides):
    kw = {**MOUNTS[name], **overrides}
    return mounting.mount(kw.pop("arm"), **kw)


@pytest.mark.parametrize("name", sorted(MOUNTS))
def test_kinematics_match_mujoco_c(name):
    mt = mounted(name)
    robot = jc.load_robot(mt.model)
    d = mujoco.MjData(mt.model)
    fk = jax.jit(jc.kinematics.forward)
    rng = np.random.default_rng(1)
    lo = np.where(robot.limited > 0, robot.q_lo, -np.pi)
    hi = np.where(robot.limited > 0, robot.q_hi, np.pi)
    for _ in range(30):
        q, q_base = rng.uniform(lo, hi), rng.uniform(-2, 2, 3)
        p, R, J, p_wb, R_wb = mujoco_reference(mt.model, d, robot, q, q_base)
        kin = fk(robot, jnp.asarray(q, DTYPE))
        np.testing.assert_allclose(kin.p, p, **tol(f32=2e-5))
        np.testing.assert_allclose(kin.R, R, **tol(f32=2e-5))
        np.testing.assert_allclose(kin.J, J, **tol(f32=2e-5))
        p2, R2 = jc.base_pose(robot, jnp.asarray(q_base, DTYPE))
        np.testing.assert_allclose(p2, p_wb, **tol(f32=2e-5))
        np.testing.assert_allclose(R2, R_wb, **tol(f32=2e-5))


def test_mounted_model_is_what_load_robot_and_the_plants_expect():
    mt = mounted("panda7", qdot_max=1.5)
    m = mt.model
    robot = jc.load_robot(m)
    assert robot.base_joint_names == mounting.BASE_JOINTS
    assert robot.joint_names == tuple(f"arm/j{i}" for i in range(1, 8))
    assert mt.joint_names == robot.joint_names + ("tool/finger_left", "tool/finger_right")
    np.testing.assert_allclose(robot.qdot_max, 1.5)  # read back from the velocity servos
    np.testing.assert_allclose(robot.base_vel_max, 1.0)
    np.testing.assert_allclose(robot.q_home, MOUNTS["panda7"]["home"], atol=1e-12)
    assert robot.object_names == ("base_body",)
    np.testing.assert_allclose(robot.objects[0].half_size, MOUNTS["panda7"]["base_size"])
    assert m.nu == m.njnt == 12, "a velocity servo on every joint, the fingers included"
    assert np.all(m.body_gravcomp[2:] == 1), "every arm and tool body is gravity compensated"
    # The tool sits at the flange: the TCP is 0.1034 m out along the flange's z.
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_kinematics(m, d)
    body = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)
    np.testing.assert_allclose(d.xpos[body("arm/link0")] - d.xpos[body("base")], (0.2, 0, 0.35))
    np.testing.assert_allclose(d.xpos[body("base")], (0, 0, 0.35))  # the box on the floor
    site = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n)
    flange = d.site_xpos[site("arm/flange")], d.site_xmat[site("arm/flange")].reshape(3, 3)
    np.testing.assert_allclose(
        d.site_xpos[site("tcp")], flange[0] + 0.1034 * flange[1][:, 2], atol=1e-12
    )
    # The MJCF round-trips, and a zero command holds the arm still under gravity.
    again = mujoco.MjModel.from_xml_string(mt.spec.to_xml())
    assert (again.nq, again.nu, again.nkey) == (m.nq, m.nu, m.nkey)
    q0 = d.qpos.copy()
    for _ in range(500):
        mujoco.mj_step(m, d)
    assert np.abs(d.qpos - q0).max() < 1e-6


@pytest.mark.parametrize(
    "overrides, message",
    [
        (dict(tcp_site="nope"), r"no site named 'nope' in the tool; its sites: \['tcp'\]"),
        (dict(flange_site="wrist"), r"no site named 'wrist' in the arm .*\['flange'\]"),
        (dict(arm_root="torso"), r"no body named 'torso' in the arm; bodies: \['link0'"),
        (dict(pos=(0.1, 0, np.nan)), r"pos must be 3 finite numbers"),
        (dict(pos=(0.1, 0)), r"pos must be 3 finite numbers"),
        (dict(quat=(0, 0, 0, 0)), r"quat must be a non-zero quaternion"),
        (dict(pos=(0.1, 0, 0.2)), r"pos \[0.1, 0.0, 0.2\] lies inside the base box"),
        (dict(home=dict(j9=0.0)), r"home names unknown joints \['j9'\]"),
        (dict(home=(0, 1)), r"home \(the arm's 7 joints"),
        (dict(qdot_max=-1.0), r"qdot_max must be positive for every joint"),
        (dict(kv=dict(j1=1.0)), r"kv must give every joint .* missing \['j2'"),
        (dict(base_size=(0.3, 0.3, 0)), r"base_size must be positive half sizes"),
        (dict(arm=ARMS / "missing.xml"), r"arm file '.*missing.xml' does not exist"),
        (dict(arm="<mujoco><worldbody><body/>"), r"MuJoCo could not load the arm"),
    ],
)
def test_clear_errors(overrides, message):
    with pytest.raises(mounting.InvalidMount, match=message):
        mounted("panda7", **overrides)


def test_ball_and_free_joints_are_refused():
    ball = "<mujoco><worldbody><body name='l'><joint name='b' type='ball'/><geom size='.1'/><site name='tcp'/></body></worldbody></mujoco>"
    with pytest.raises(mounting.InvalidMount, match="joint 'b' of the arm is a ball joint"):
        mounting.mount(ball)
    assert issubclass(mounting.InvalidMount, jc.InvalidModel)


@pytest.mark.parametrize("name", sorted(MOUNTS))
def test_an_arm_we_did_not_write_for_runs_the_operator_experiment(name):
    """Sec. IV-C on a mounted arm: local work with the base still, then the far target
    is reached because the base takes over at a constraint."""
    r = experiments.run("operator", dtype=DTYPE, model=mounted(name).model)
    tr, t = r.traj, r.t
    robot = jc.load_robot(mounted(name).model)
    base = np.abs(tr.base_cmd).max(axis=1)
    assert base[t < 10.0].max() < 1e-9, "local work: the base stays still"
    assert 10.0 < r.events["t_activation"] < 16.0, "a constraint activates on the long reach"
    assert np.linalg.norm(tr.q_base[-1, :2]) > 0.6, "and the base takes over"
    _, _, _, _, scenario = experiments.setup("operator", model=mounted(name).model)
    err = np.linalg.norm(tr.p_tcp_world - np.asarray(scenario.target_pos), axis=1)
    far = np.searchsorted(t, 29.7)  # the far target, before stepping back (presets.py, c)
    assert err[far] < 0.01 and err[-1] < 0.01, "the operator's motion is done"
    assert np.all(tr.q >= np.asarray(robot.q_lo)) and np.all(tr.q <= np.asarray(robot.q_hi))
    assert tr.out.diag.measures["distance"]["distance"][:, 0].min() > 0, (
        "the TCP sphere stays out of the base box"
    )
