"""Loading robots from MJCF: what is read, and the errors for models we cannot use."""

import re

import mujoco
import numpy as np
import pytest

import jaxcollab as jc
from jaxcollab import mjcf, models

from helpers import MODELS, PLANAR_2R
from test_kinematics import TRICKY


def test_reads_chain_limits_and_objects():
    robot = jc.load_robot(TRICKY)
    assert robot.joint_names == ("a1", "a2", "a3", "a4")  # the side branch is ignored
    assert robot.arm.slide == (False, True, False, False)
    np.testing.assert_allclose(robot.limited, [0, 1, 1, 0])
    np.testing.assert_allclose(robot.q_lo[1:3], [-0.3, np.deg2rad(-1)])  # MJCF angles: degrees
    assert np.all(np.isinf(robot.qdot_max))  # no velocity actuators
    (box,) = robot.objects
    assert isinstance(box, jc.geometry.Box) and box.frame == "base"
    np.testing.assert_allclose(box.half_size, [0.5, 0.5, 1.0])


def test_velocity_limits_from_actuators():
    robot = jc.load_robot(PLANAR_2R, base_joints=())
    np.testing.assert_allclose(robot.qdot_max, [2, 3])
    assert robot.base.n == 0 and np.all(np.isinf(robot.base_vel_max))
    xml = (MODELS / "mobile_lwr4.xml").read_text()
    stuck = xml.replace(
        'joint="base_yaw" kv="5000"\n              ctrlrange="-1 1"',
        'joint="base_yaw" kv="5000"\n              ctrlrange="0 1"',
    )
    assert stuck != xml
    with pytest.raises(jc.InvalidModel, match="base velocity limits .* must be > 0"):
        jc.load_robot(stuck)


WORLD_WALL = TRICKY.replace(
    "<worldbody>",
    '<worldbody><geom name="wall" type="plane" size="1 1 0.1" pos="2 0 0" zaxis="-1 0 0"/>'
    '<geom name="ball" type="sphere" size="0.2" pos="1 1 1"/><geom name="cyl" type="cylinder" size="0.1 0.1"/>',
)


def test_explicit_world_objects():
    robot = jc.load_robot(WORLD_WALL, object_geoms=["wall", "ball"])
    wall, ball = robot.objects
    assert wall.frame == ball.frame == "world"
    np.testing.assert_allclose(wall.normal, [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(wall.offset, -2, atol=1e-12)
    np.testing.assert_allclose(ball.center, [1, 1, 1])


@pytest.mark.parametrize(
    "mjcf,kwargs,message",
    [
        (
            TRICKY,
            dict(tcp_site="tool"),
            "no site named 'tool' in the model; available sites: ['tcp']",
        ),
        (
            TRICKY,
            dict(arm_joints=["a1", "a2", "a3", "a5"]),
            "no joint named 'a5' (given as an arm joint); available joints: "
            "['base_x', 'base_y', 'base_yaw', 'a1', 'a2', 'a3', 'side', 'a4']",
        ),
        (
            TRICKY,
            dict(arm_joints=["a1", "a2", "a3", "side"]),
            "arm joint 'side' is not on the chain from the base body to site 'tcp' (that chain "
            "has joints ['a1', 'a2', 'a3', 'a4']); the arm must be a single chain ending at the TCP",
        ),
        (
            TRICKY,
            dict(arm_joints=["a1", "a2", "a4"]),
            "joints ['a3'] lie on the chain to 'tcp' but are not in arm_joints",
        ),
        (
            TRICKY,
            dict(arm_joints=["a2", "a1", "a3", "a4"]),
            "arm_joints must follow the chain order ['a1', 'a2', 'a3', 'a4']",
        ),
        (
            TRICKY,
            dict(base_joints=("base_x", "base_yaw")),
            "the joints from the world to the base body are ['base_x', 'base_y', 'base_yaw']; "
            "expected exactly base_joints ['base_x', 'base_yaw'] in that order",
        ),
        (
            TRICKY.replace(
                '<joint name="a4" axis="0 0 1" ref="0.3"/>', '<joint name="a4" type="ball"/>'
            ),
            {},
            "joint 'a4' between the base and the TCP is a ball joint; only hinge and slide "
            "joints are supported in the arm",
        ),
        (
            WORLD_WALL,
            dict(object_geoms=["cyl"]),
            "geom 'cyl' is a cylinder; constraint objects must be spheres, boxes, capsules or planes",
        ),
        (TRICKY, dict(object_geoms=["nope"]), "no geom named 'nope'"),
        ("/no/such/robot.xml", {}, "MJCF file '/no/such/robot.xml' does not exist"),
        ("<mujoco><worldbody><bad/></worldbody></mujoco>", {}, "MuJoCo could not load the model"),
    ],
)
def test_bad_models_fail_at_load_time(mjcf, kwargs, message):
    with pytest.raises(jc.InvalidModel, match=re.escape(message)):
        jc.load_robot(mjcf, **kwargs)


def test_object_on_moving_link_is_refused():
    xml = TRICKY.replace(
        '<geom size=".05" mass="1"/><site', '<geom name="hand" size=".05" mass="1"/><site'
    )
    with pytest.raises(
        jc.InvalidModel, match=re.escape("geom 'hand' moves with joint(s) of body 'l3'")
    ):
        jc.load_robot(xml, object_geoms=["hand"])


@pytest.mark.parametrize("name", models.ROBOTS)
def test_bindings_agree_with_mujocos_named_access(name):
    """mjcf.bind's addresses, read back through MuJoCo's own named accessors."""
    m = mujoco.MjModel.from_xml_path(str(models.path(name)))
    robot = jc.load_robot(m)
    at = mjcf.bind(m, robot, "the test")
    for names, qpos, qvel, act in (
        (robot.joint_names, at.arm_qpos, at.arm_qvel, at.arm_act),
        (robot.base_joint_names, at.base_qpos, at.base_qvel, at.base_act),
    ):
        assert list(qpos) == [m.joint(n).qposadr[0] for n in names]
        assert list(qvel) == [m.joint(n).dofadr[0] for n in names]
        assert [m.joint(m.actuator(a).trnid[0]).name for a in act] == list(names)
    assert at.tcp_body == m.site(robot.tcp_site).bodyid[0]
    d = at.reset(m, mujoco.MjData(m))
    np.testing.assert_array_equal(d.qpos, m.keyframe("home").qpos)
    np.testing.assert_allclose(d.qpos[at.arm_qpos], robot.q_home, rtol=1e-6)  # float32 too
    np.testing.assert_allclose(d.site(robot.tcp_site).xpos, d.site_xpos[at.tcp_site])
    one = re.sub(r'<velocity joint="q2"[^>]*>', "", PLANAR_2R)  # q2 without an actuator
    bare = mujoco.MjModel.from_xml_string(one)
    with pytest.raises(jc.InvalidModel, match="have no actuator; the test drives"):
        mjcf.bind(bare, jc.load_robot(bare, base_joints=()), "the test")
