"""The robot description jitted code uses, read from an MJCF model with MuJoCo."""

import dataclasses
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxcollab import geometry
from jaxcollab import mjcf as mjcf_io
from jaxcollab.errors import InvalidModel


@dataclasses.dataclass(frozen=True)
class Chain:
    """A serial chain of hinge/slide joints between two frames.

    Element ``i < n`` is the fixed transform from the frame after joint ``i - 1``'s
    motion (the chain's root frame for ``i = 0``) to joint ``i``'s anchor; element
    ``n`` leads from the last joint to the chain's end frame. Joint motion follows
    MuJoCo: a hinge rotates about its anchor by ``q - qpos0``, a slide translates.
    """

    R_fixed: jax.Array  # (n + 1, 3, 3)
    p_fixed: jax.Array  # (n + 1, 3)
    axis: jax.Array  # (n, 3) joint axis in its body frame
    qpos0: jax.Array  # (n,) MuJoCo reference position of each joint
    slide: tuple[bool, ...]  # static: joint type per element

    @property
    def n(self):
        return len(self.slide)


jax.tree_util.register_dataclass(
    Chain, data_fields=["R_fixed", "p_fixed", "axis", "qpos0"], meta_fields=["slide"]
)


@dataclasses.dataclass(frozen=True)
class Robot:
    """Arm chain, base joints, limits and constraint objects of a mobile manipulator.

    A pytree: arrays are leaves, names and joint types are static. Frames: ``arm``
    goes from the base frame B (the body the base joints move) to the TCP site;
    ``base`` goes from the world to B.
    """

    arm: Chain
    base: Chain
    q_lo: jax.Array  # (nj,) lower joint limits [rad or m] (-1 where unlimited)
    q_hi: jax.Array  # (nj,) upper joint limits (+1 where unlimited)
    limited: jax.Array  # (nj,) 1.0 where the joint has limits, else 0.0
    qdot_max: jax.Array  # (nj,) joint velocity limits [rad/s or m/s] (inf: none)
    base_vel_max: jax.Array  # (3,) limits on (vx, vy, wz) [m/s, m/s, rad/s]
    q_home: jax.Array  # (nj,) arm joints of keyframe "home" (else qpos0)
    objects: tuple  # geometry primitives usable by the distance constraint
    joint_names: tuple[str, ...]  # static
    base_joint_names: tuple[str, ...]  # static
    object_names: tuple[str, ...]  # static
    tcp_site: str  # static

    @property
    def nj(self):
        return self.arm.n

    def astype(self, dtype):
        """A copy whose float leaves have ``dtype`` (the controller computes in it)."""
        cast = lambda x: (
            jnp.asarray(x, dtype) if jnp.issubdtype(jnp.result_type(x), jnp.floating) else x
        )
        return jax.tree.map(cast, self)

    def with_objects(self, objects, names=None):
        """A copy whose constraint objects are ``objects`` (primitives of ``geometry``)."""
        objects = tuple(objects)
        names = (
            tuple(names) if names is not None else tuple(f"object{i}" for i in range(len(objects)))
        )
        if len(names) != len(objects):
            raise InvalidModel(f"{len(names)} names for {len(objects)} objects")
        for name, o in zip(names, objects):
            geometry.validate(o, name)
        return dataclasses.replace(self, objects=objects, object_names=names)


jax.tree_util.register_dataclass(
    Robot,
    data_fields=[
        "arm",
        "base",
        "q_lo",
        "q_hi",
        "limited",
        "qdot_max",
        "base_vel_max",
        "q_home",
        "objects",
    ],
    meta_fields=["joint_names", "base_joint_names", "object_names", "tcp_site"],
)


def _chain(m, root, tip, end_pos, end_quat, joints):
    """Fixed transforms and axes of ``joints`` along the bodies from root to tip."""
    R, p = np.eye(3), np.zeros(3)  # accumulated fixed transform since the last joint
    R_fixed, p_fixed, axes, qpos0, slide = [], [], [], [], []
    for b in mjcf_io.body_path(m, root, tip):
        p = p + R @ m.body_pos[b]
        R = R @ mjcf_io.quat2mat(m.body_quat[b])
        for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
            if j not in joints:  # validated by the caller
                raise AssertionError(j)
            anchor = m.jnt_pos[j]
            R_fixed.append(R)
            p_fixed.append(p + R @ anchor)
            axes.append(m.jnt_axis[j].copy())
            qpos0.append(m.qpos0[m.jnt_qposadr[j]])
            slide.append(int(m.jnt_type[j]) == mjcf_io.SLIDE)
            R, p = np.eye(3), -anchor
    R_fixed.append(R @ mjcf_io.quat2mat(end_quat))
    p_fixed.append(p + R @ end_pos)
    return Chain(
        R_fixed=np.array(R_fixed),
        p_fixed=np.array(p_fixed),
        axis=np.array(axes).reshape(-1, 3),
        qpos0=np.array(qpos0),
        slide=tuple(slide),
    )


def load_robot(
    mjcf,
    *,
    tcp_site: str = "tcp",
    arm_joints: Sequence[str] | None = None,
    base_joints: Sequence[str] = ("base_x", "base_y", "base_yaw"),
    object_geoms: Sequence[str] | None = None,
    qdot_max=None,
) -> Robot:
    """Read a mobile manipulator from MJCF: a bundled model's name (``"mobile_lwr4"``,
    see :mod:`jaxcollab.models`), a path, an XML string or an ``MjModel``.

    Args:
        mjcf: the model.
        tcp_site: site at the tool control point.
        arm_joints: the arm's joints in chain order; default: every joint between
            the base body and the TCP site. Only hinge and slide joints.
        base_joints: joints that move the base in the plane, in (x, y, yaw) order;
            ``()`` for a fixed-base arm (then the base frame is the world).
        object_geoms: geoms to use as distance-constraint objects (sphere, box,
            capsule, plane; rigidly attached to the base or to the world). Default:
            the supported geoms of the base body itself.
        qdot_max: joint velocity limits overriding the velocity actuators' ctrlrange.

    Raises:
        InvalidModel: with what was available, for a missing site or joint, a ball
            or free joint in the arm, joints off the chain to the TCP, etc.
    """
    m = mjcf_io.load_model(mjcf)
    d = mujoco.MjData(m)
    sites = mjcf_io.names(m, mujoco.mjtObj.mjOBJ_SITE, m.nsite)
    joints = mjcf_io.names(m, mujoco.mjtObj.mjOBJ_JOINT, m.njnt)
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, tcp_site)
    if site < 0:
        raise InvalidModel(f"no site named {tcp_site!r} in the model; available sites: {sites}")

    def joint_id(name, role):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        if j < 0:
            raise InvalidModel(
                f"no joint named {name!r} (given as {role}); available joints: {joints}"
            )
        return j

    tip = m.site_bodyid[site]
    base_ids = [joint_id(n, "a base joint") for n in base_joints]
    base_body = m.jnt_bodyid[base_ids[-1]] if base_ids else 0
    if mjcf_io.body_path(m, base_body, tip) is None:
        raise InvalidModel(
            f"site {tcp_site!r} is not below the base body "
            f"{mjcf_io.name(m, mujoco.mjtObj.mjOBJ_BODY, base_body)!r} moved by {base_joints[-1]!r}"
        )
    on_base_path = mjcf_io.joints_on_path(m, 0, base_body) if base_ids else []
    if on_base_path != base_ids:
        raise InvalidModel(
            f"the joints from the world to the base body are {[joints[j] for j in on_base_path]}"
            f"; expected exactly base_joints {list(base_joints)} in that order"
        )
    on_path = mjcf_io.joints_on_path(m, base_body, tip)
    path_names = [joints[j] for j in on_path]
    if arm_joints is None:
        arm_ids = on_path
    else:
        arm_ids = [joint_id(n, "an arm joint") for n in arm_joints]
        for n, j in zip(arm_joints, arm_ids):
            if j not in on_path:
                raise InvalidModel(
                    f"arm joint {n!r} is not on the chain from the base body to site "
                    f"{tcp_site!r} (that chain has joints {path_names}); the arm must be "
                    "a single chain ending at the TCP"
                )
        missing = [joints[j] for j in on_path if j not in arm_ids]
        if missing:
            raise InvalidModel(
                f"joints {missing} lie on the chain to {tcp_site!r} but are not in "
                f"arm_joints; the chain has joints {path_names}"
            )
        if arm_ids != on_path:
            raise InvalidModel(
                f"arm_joints must follow the chain order {path_names}, got {list(arm_joints)}"
            )
    for j in arm_ids:
        if int(m.jnt_type[j]) not in (mjcf_io.HINGE, mjcf_io.SLIDE):
            kind = "ball" if int(m.jnt_type[j]) == mjcf_io.BALL else "free"
            raise InvalidModel(
                f"joint {joints[j]!r} between the base and the TCP is a {kind} joint; "
                "only hinge and slide joints are supported in the arm"
            )
    if not arm_ids:
        raise InvalidModel(f"no joints between the base body and site {tcp_site!r}")
    for j, n in zip(base_ids, base_joints):
        if int(m.jnt_type[j]) not in (mjcf_io.HINGE, mjcf_io.SLIDE):
            raise InvalidModel(f"base joint {n!r} must be a hinge or a slide")

    arm = _chain(m, base_body, tip, m.site_pos[site], m.site_quat[site], set(arm_ids))
    base = _chain(m, 0, base_body, np.zeros(3), np.array([1.0, 0, 0, 0]), set(base_ids))

    limited = np.array([bool(m.jnt_limited[j]) for j in arm_ids])
    rng = np.array([m.jnt_range[j] for j in arm_ids])
    q_lo = np.where(limited, rng[:, 0], -1.0)
    q_hi = np.where(limited, rng[:, 1], 1.0)
    bad = [joints[j] for j, lo, hi, lim in zip(arm_ids, q_lo, q_hi, limited) if lim and not lo < hi]
    if bad:
        raise InvalidModel(f"joints {bad} have empty ranges (lower >= upper)")
    if qdot_max is None:
        qdot_max = mjcf_io.velocity_limits(m, arm_ids)
    qdot_max = np.asarray(qdot_max, dtype=float)
    if qdot_max.shape != (len(arm_ids),) or not np.all(qdot_max > 0):
        raise InvalidModel(f"qdot_max must be {len(arm_ids)} positive values, got {qdot_max}")
    # (vx, vy, wz) limits; a base of other than three joints gets none.
    base_vel_max = (
        mjcf_io.velocity_limits(m, base_ids) if len(base_ids) == 3 else np.full(3, np.inf)
    )
    if not np.all(base_vel_max > 0):
        raise InvalidModel(
            f"base velocity limits {base_vel_max} (|ctrlrange| of the base actuators) must be > 0"
        )

    qpos = mjcf_io.home_qpos(m)
    q_home = np.array([qpos[m.jnt_qposadr[j]] for j in arm_ids])

    # Constraint objects, from the model at qpos0 (they are rigidly attached).
    mujoco.mj_kinematics(m, d)
    R_base_world = d.xmat[base_body].reshape(3, 3).T
    p_base_world = -R_base_world @ d.xpos[base_body]
    geoms = mjcf_io.names(m, mujoco.mjtObj.mjOBJ_GEOM, m.ngeom)
    if object_geoms is None:
        gids = [
            g
            for g in range(m.ngeom)
            if m.geom_bodyid[g] == base_body and m.geom_type[g] in mjcf_io.SUPPORTED
        ]
    else:
        gids = []
        for n in object_geoms:
            g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)
            if g < 0:
                raise InvalidModel(f"no geom named {n!r}; available geoms: {geoms}")
            if int(m.geom_type[g]) not in mjcf_io.SUPPORTED:
                raise InvalidModel(
                    f"geom {n!r} is a {mjcf_io.GEOM_NAMES.get(int(m.geom_type[g]), 'geom of another type')}; constraint "
                    "objects must be spheres, boxes, capsules or planes"
                )
            gids.append(g)
    objects = []
    for g in gids:
        root = mjcf_io.welded_root(m, m.geom_bodyid[g])
        if root == base_body:
            frame = "base"
        elif root == 0:
            frame = "world"
        else:
            raise InvalidModel(
                f"geom {geoms[g]!r} moves with joint(s) of body "
                f"{mjcf_io.name(m, mujoco.mjtObj.mjOBJ_BODY, root)!r}; constraint objects must be "
                "attached rigidly to the base or to the world"
            )
        objects.append(mjcf_io.geom_object(m, d, g, R_base_world, p_base_world, frame))

    robot = Robot(
        arm=arm,
        base=base,
        q_lo=q_lo,
        q_hi=q_hi,
        limited=limited.astype(float),
        qdot_max=qdot_max,
        base_vel_max=np.asarray(base_vel_max, dtype=float),
        q_home=q_home,
        objects=tuple(objects),
        joint_names=tuple(joints[j] for j in arm_ids),
        base_joint_names=tuple(base_joints),
        object_names=tuple(geoms[g] for g in gids),
        tcp_site=tcp_site,
    )
    # On the device once, so a jitted call does not copy NumPy arrays every time.
    return jax.tree.map(jnp.asarray, robot)
