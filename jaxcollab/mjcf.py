"""Reading MJCF models with MuJoCo: names, body paths, actuators, geoms (host only).

The helpers :func:`jaxcollab.load_robot` builds a :class:`jaxcollab.Robot` from.
"""

import dataclasses
import os
from collections.abc import Sequence

import mujoco
import numpy as np

from jaxcollab import geometry, models
from jaxcollab.errors import InvalidModel

# MuJoCo's enums as plain ints (model arrays hold ints, which never equal the enums).
HINGE, SLIDE, BALL = (
    int(mujoco.mjtJoint.mjJNT_HINGE),
    int(mujoco.mjtJoint.mjJNT_SLIDE),
    int(mujoco.mjtJoint.mjJNT_BALL),
)
SPHERE, BOX, CAPSULE, PLANE = (
    int(mujoco.mjtGeom.mjGEOM_SPHERE),
    int(mujoco.mjtGeom.mjGEOM_BOX),
    int(mujoco.mjtGeom.mjGEOM_CAPSULE),
    int(mujoco.mjtGeom.mjGEOM_PLANE),
)
SUPPORTED = {SPHERE, BOX, CAPSULE, PLANE}
GEOM_NAMES = {int(t): t.name[len("mjGEOM_") :].lower() for t in mujoco.mjtGeom.__members__.values()}


def name(m, obj, i):
    return mujoco.mj_id2name(m, obj, i) or f"<unnamed {i}>"


def names(m, obj, n):
    return [name(m, obj, i) for i in range(n)]


def quat2mat(quat):
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat, dtype=float))
    return R.reshape(3, 3)


def body_path(m, root, tip):
    """Bodies strictly below ``root`` down to ``tip`` (inclusive), root first."""
    path = []
    b = tip
    while b != root:
        if b == 0:
            return None
        path.append(b)
        b = m.body_parentid[b]
    return path[::-1]


def joints_on_path(m, root, tip):
    return [
        j
        for b in body_path(m, root, tip)
        for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b])
    ]


def load_model(mjcf):
    if isinstance(mjcf, mujoco.MjModel):
        return mjcf
    try:
        if isinstance(mjcf, str) and mjcf.lstrip().startswith("<"):
            return mujoco.MjModel.from_xml_string(mjcf)
        path = os.fspath(models.resolve(mjcf))
        if not os.path.exists(path):
            raise InvalidModel(f"MJCF file {path!r} does not exist")
        return mujoco.MjModel.from_xml_path(path)
    except ValueError as e:  # MuJoCo's XML errors
        if isinstance(e, InvalidModel):
            raise
        raise InvalidModel(f"MuJoCo could not load the model: {e}") from e


def joint_actuators(m: mujoco.MjModel, joint_names: Sequence[str], user: str) -> np.ndarray:
    """The actuator driving each named joint (the first with a joint transmission).

    Args:
        m: the model.
        joint_names: joints that must each have an actuator.
        user: who needs them, for the error message (e.g. ``"MjxPlant"``).

    Raises:
        InvalidModel: naming every joint without an actuator.
    """
    by_joint = {}
    for a in range(m.nu):
        if int(m.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT):
            by_joint.setdefault(int(m.actuator_trnid[a, 0]), a)
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in joint_names]
    missing = [n for n, j in zip(joint_names, ids) if j not in by_joint]
    if missing:
        raise InvalidModel(
            f"joints {missing} have no actuator; {user} drives every arm and base joint "
            "through a velocity actuator"
        )
    return np.array([by_joint[j] for j in ids], dtype=int)


def velocity_limits(m, joints):
    """|ctrlrange| of the velocity actuator driving each joint (inf where none)."""
    limits = np.full(len(joints), np.inf)
    for a in range(m.nu):
        if int(m.actuator_trntype[a]) != int(mujoco.mjtTrn.mjTRN_JOINT):
            continue
        kv = m.actuator_gainprm[a, 0]
        is_velocity = (
            int(m.actuator_biastype[a]) == int(mujoco.mjtBias.mjBIAS_AFFINE)
            and m.actuator_biasprm[a, 1] == 0
            and kv != 0
            and m.actuator_biasprm[a, 2] == -kv
        )
        j = m.actuator_trnid[a, 0]
        if is_velocity and m.actuator_ctrllimited[a] and j in joints:
            limits[joints.index(j)] = np.min(np.abs(m.actuator_ctrlrange[a]))
    return limits


def geom_object(m, d, g, R_base_world, p_base_world, frame):
    """A geometry primitive for geom ``g``, in B (``frame="base"``) or the world."""
    if frame == "base":
        R = R_base_world @ d.geom_xmat[g].reshape(3, 3)
        c = R_base_world @ d.geom_xpos[g] + p_base_world
    else:
        R, c = d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g].copy()
    size = m.geom_size[g]
    t = int(m.geom_type[g])
    if t == SPHERE:
        return geometry.Sphere(center=c, radius=size[0], frame=frame)
    if t == BOX:
        return geometry.Box(center=c, R=R, half_size=size[:3].copy(), frame=frame)
    if t == CAPSULE:
        h = R[:, 2] * size[1]
        return geometry.Capsule(p0=c - h, p1=c + h, radius=size[0], frame=frame)
    if t == PLANE:  # solid below the plane's z = 0
        return geometry.HalfSpace(normal=R[:, 2], offset=R[:, 2] @ c, frame=frame)
    raise AssertionError(t)


def welded_root(m, b):
    """The nearest ancestor-or-self of body ``b`` reached through jointless bodies."""
    while b != 0 and m.body_jntnum[b] == 0:
        b = m.body_parentid[b]
    return b


def home_key(m) -> int:
    """The index of keyframe ``home``, or -1 where the model has none."""
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home")


def home_qpos(m) -> np.ndarray:
    """The full ``qpos`` of keyframe ``home``, else the model's ``qpos0``."""
    key = home_key(m)
    return (m.key_qpos[key] if key >= 0 else m.qpos0).copy()


@dataclasses.dataclass(frozen=True, eq=False)
class Bindings:
    """Where a robot's quantities sit in its ``MjModel`` (host ints), built once by
    :func:`bind` and read by the MJX plant, the viewer, the video writer and the
    loopback robot."""

    arm_qpos: np.ndarray  # (nj,) qpos address of each arm joint
    arm_qvel: np.ndarray  # (nj,) its dof address
    arm_act: np.ndarray  # (nj,) the actuator driving it
    base_qpos: np.ndarray  # (nb,) the same for the base joints (x, y, yaw)
    base_qvel: np.ndarray
    base_act: np.ndarray
    tcp_site: int  # the TCP site
    tcp_body: int  # the body that carries it
    home_key: int  # keyframe "home", -1 where none

    def reset(self, m, d):
        """``d`` at keyframe ``home`` (else ``qpos0``), forwarded."""
        if self.home_key >= 0:
            mujoco.mj_resetDataKeyframe(m, d, self.home_key)
        else:
            mujoco.mj_resetData(m, d)
        mujoco.mj_forward(m, d)
        return d


def bind(m, robot, user: str, *, actuators=True) -> Bindings:
    """The :class:`Bindings` of ``robot`` (a :class:`jaxcollab.Robot` loaded from ``m``).

    Args:
        user: who needs them, named in the error for a joint without an actuator.
        actuators: require an actuator (joint transmission) on every arm and base
            joint; without, the ``*_act`` arrays are empty.
    """
    jid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)
    arm = np.array([jid(n) for n in robot.joint_names], dtype=int)
    base = np.array([jid(n) for n in robot.base_joint_names], dtype=int)
    act = lambda names: joint_actuators(m, names, user) if actuators else np.zeros(0, dtype=int)
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, robot.tcp_site)
    return Bindings(
        arm_qpos=m.jnt_qposadr[arm].astype(int),
        arm_qvel=m.jnt_dofadr[arm].astype(int),
        arm_act=act(robot.joint_names),
        base_qpos=m.jnt_qposadr[base].astype(int),
        base_qvel=m.jnt_dofadr[base].astype(int),
        base_act=act(robot.base_joint_names),
        tcp_site=int(site),
        tcp_body=int(m.site_bodyid[site]),
        home_key=home_key(m),
    )
