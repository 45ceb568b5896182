"""Any MJCF arm (and tool) on the omnidirectional base, with MuJoCo's model editing
(``mujoco.MjSpec``, ``attach``): a model :func:`jaxcollab.load_robot` accepts."""

import os
from collections.abc import Mapping
from typing import NamedTuple

import mujoco
import numpy as np

from jaxcollab.errors import InvalidMount

BASE_JOINTS = ("base_x", "base_y", "base_yaw")


class Mounted(NamedTuple):
    """A mobile manipulator built by :func:`mount`."""

    spec: mujoco.MjSpec  # the edited spec (``spec.to_xml()`` gives the MJCF)
    model: mujoco.MjModel  # compiled; ``load_robot(model)`` reads it
    joint_names: tuple[str, ...]  # every arm and tool joint (prefixed), tree order


def _spec(mjcf, what):
    if isinstance(mjcf, mujoco.MjSpec):
        return mjcf.copy()
    try:
        if isinstance(mjcf, str) and mjcf.lstrip().startswith("<"):
            return mujoco.MjSpec.from_string(mjcf)
        path = os.fspath(mjcf)
        if not os.path.exists(path):
            raise InvalidMount(f"{what} file {path!r} does not exist")
        return mujoco.MjSpec.from_file(path)
    except ValueError as e:
        if isinstance(e, InvalidMount):
            raise
        raise InvalidMount(f"MuJoCo could not load the {what}: {e}") from e


def _vector(x, n, name):
    v = np.asarray(x, dtype=float)
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise InvalidMount(f"{name} must be {n} finite numbers, got {x!r}")
    return v


def _per_joint(x, names, what, *, finite=True):
    """A scalar, a sequence in joint order or a {joint: value} mapping, as an array."""
    if isinstance(x, Mapping):
        unknown, missing = sorted(set(x) - set(names)), [n for n in names if n not in x]
        if unknown or missing:
            raise InvalidMount(
                f"{what} must give every joint {list(names)}; unknown {unknown}, missing {missing}"
            )
        x = [x[n] for n in names]
    v = np.broadcast_to(np.asarray(x, dtype=float), (len(names),)) if np.ndim(x) == 0 else x
    v = np.asarray(v, dtype=float)
    if v.shape != (len(names),) or np.isnan(v).any() or (finite and not np.isfinite(v).all()):
        raise InvalidMount(
            f"{what} must be one value or {len(names)} for joints {list(names)}, got {x!r}"
        )
    if not np.all(v > 0):
        raise InvalidMount(f"{what} must be positive for every joint {list(names)}, got {v}")
    return v


def _prepare(child, root_body, what):
    """The root body of ``child``, made attachable: actuators and keys removed,
    gravity compensated, options set to the base's."""
    bodies = {b.name: b for b in child.bodies if b.name}
    if root_body is None:
        root = child.worldbody.first_body()
        if root is None:
            raise InvalidMount(f"the {what} has no body under its worldbody")
    elif root_body not in bodies:
        raise InvalidMount(f"no body named {root_body!r} in the {what}; bodies: {sorted(bodies)}")
    else:
        root = bodies[root_body]
    for j in child.joints:
        if j.type not in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
            kind = "free" if j.type == mujoco.mjtJoint.mjJNT_FREE else "ball"
            raise InvalidMount(
                f"joint {j.name!r} of the {what} is a {kind} joint; a mounted {what} "
                "may have hinge and slide joints only"
            )
    for a in list(child.actuators):  # replaced by velocity servos
        child.delete(a)
    for k in list(child.keys):  # the base's keyframe is built from the arm's home
        child.delete(k)
    for b in child.bodies:
        b.gravcomp = 1.0  # velocity servos cannot hold a pose against gravity (models/README)
    # The base's options (else MuJoCo warns of a conflict when attaching).
    child.option.timestep, child.option.integrator = 1e-3, mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    return root


def _base(size, mass):
    spec = mujoco.MjSpec()
    spec.modelname = "mobile_manipulator"
    spec.compiler.degree = False
    spec.option.timestep = 1e-3
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.global_.offwidth, spec.visual.global_.offheight = 1280, 960
    world = spec.worldbody
    world.add_light(
        name="sun", pos=[0, 0, 6], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    )
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0, 0, 0.05],
        contype=0,
        conaffinity=0,
        rgba=[0.3, 0.32, 0.35, 1],
    )
    base = world.add_body(name="base", pos=[0, 0, size[2]])
    slide, hinge = mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_HINGE
    for name, kind, axis, armature in (
        ("base_x", slide, [1, 0, 0], 5.0),
        ("base_y", slide, [0, 1, 0], 5.0),
        ("base_yaw", hinge, [0, 0, 1], 2.0),
    ):
        base.add_joint(name=name, type=kind, axis=axis, armature=armature, damping=10.0)
    base.add_geom(
        name="base_body",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=size,
        mass=mass,
        contype=0,
        conaffinity=0,
        group=2,
        rgba=[0.55, 0.58, 0.62, 0.6],
    )
    return spec, base


def _velocity_servo(spec, joint, kv, vmax, fmax):
    a = spec.add_actuator(name=f"act_{joint}", target=joint)
    a.trntype = mujoco.mjtTrn.mjTRN_JOINT
    a.set_to_velocity(kv=kv)
    a.ctrllimited, a.ctrlrange = 1, [-vmax, vmax]
    if np.isfinite(fmax):
        a.forcelimited, a.forcerange = 1, [-fmax, fmax]


def mount(
    arm,
    *,
    pos=(0.52, 0.0, 0.5),
    quat=(0.7071067811865476, 0.0, 0.7071067811865476, 0.0),
    tcp_site="tcp",
    tool=None,
    flange_site=None,
    arm_root=None,
    home=None,
    qdot_max=2.0,
    kv=500.0,
    force_max=np.inf,
    base_size=(0.5, 0.5, 1.0),
    base_mass=200.0,
    prefix="arm/",
    tool_prefix="tool/",
) -> Mounted:
    """Mount an MJCF arm (and optionally a tool) on the planar omnidirectional base.

    The base is the one of ``models/mobile_lwr4.xml``: body ``base`` (frame B, the
    centre of its box, which is the distance constraint's object ``base_body``) on
    world slides ``base_x``, ``base_y`` and hinge ``base_yaw`` with velocity servos
    (±1 m/s, ±1 rad/s). The arm's root body is attached in B at ``pos``/``quat``; its
    actuators are replaced by velocity servos on every joint, its bodies are gravity
    compensated, and keyframe ``home`` holds the base at the origin and the arm at
    ``home``.

    Args:
        arm: the arm: an MJCF path, XML string or ``MjSpec`` (not modified), without
            a base; hinge and slide joints only.
        pos, quat: mounting pose of the arm's root body in B [m], quat (w, x, y, z);
            the default is the LWR4's (front face, joint-1 axis along +x_B).
        tcp_site: the TCP site, in the tool if one is given, else in the arm; a site
            ``tcp`` (``load_robot``'s default) is added on it.
        tool: an optional tool (MJCF path, string or ``MjSpec``) attached at the arm's
            ``flange_site``.
        flange_site: the arm's site the tool's root body is attached at.
        arm_root: the arm's root body (default: the first body of its worldbody).
        home: arm joints of keyframe ``home``: a sequence in tree order or a
            ``{joint: value}`` mapping (unprefixed names; default: the arm's own
            ``home`` keyframe, else its reference pose).
        qdot_max: velocity limit of each joint's servo (its ctrlrange) [rad/s or m/s]:
            a scalar, a sequence or a mapping by joint name.
        kv: velocity servo gains [N m s/rad or N s/m], same forms.
        force_max: servo force limits (``inf``: none), same forms.
        base_size: half sizes of the base box [m]; it rests on the floor.
        base_mass: its mass [kg].
        prefix, tool_prefix: prepended to every name of the arm and of the tool.

    Returns:
        A :class:`Mounted`: the spec, the compiled model and the arm's joints.

    Raises:
        InvalidMount: for a missing site, body or joint (with the available names), a
            ball or free joint, a bad pose (not finite, zero quaternion, inside the
            base box) or bad servo values.
    """
    size = _vector(base_size, 3, "base_size")
    if not np.all(size > 0):
        raise InvalidMount(f"base_size must be positive half sizes, got {base_size!r}")
    p = _vector(pos, 3, "pos")
    q = _vector(quat, 4, "quat")
    if np.linalg.norm(q) < 1e-9:
        raise InvalidMount(f"quat must be a non-zero quaternion (w, x, y, z), got {quat!r}")
    q = q / np.linalg.norm(q)
    if np.all(np.abs(p) < size - 1e-6):
        raise InvalidMount(
            f"pos {p.tolist()} lies inside the base box (half sizes {size.tolist()}); "
            "mount the arm on or outside its faces"
        )

    arm_spec = _spec(arm, "arm")
    arm_sites = sorted(s.name for s in arm_spec.sites if s.name)
    arm_home = _arm_home(arm_spec, home)
    root = _prepare(arm_spec, arm_root, "arm")
    tool_spec = None
    if tool is not None:
        tool_spec = _spec(tool, "tool")
        if flange_site not in arm_sites:
            raise InvalidMount(
                f"no site named {flange_site!r} in the arm to attach the tool at; "
                f"arm sites: {arm_sites}"
            )
        tool_root = _prepare(tool_spec, None, "tool")
    tcp_sites = sorted(s.name for s in (tool_spec or arm_spec).sites if s.name)
    if tcp_site not in tcp_sites:
        raise InvalidMount(
            f"no site named {tcp_site!r} in the {'tool' if tool is not None else 'arm'}; "
            f"its sites: {tcp_sites}"
        )

    spec, base = _base(size, base_mass)
    frame = base.add_frame(name="mount", pos=p, quat=q)
    frame.attach_body(root, prefix, "")
    if tool_spec is not None:
        flange = spec.site(prefix + flange_site)
        flange.parent.add_frame(pos=flange.pos, quat=flange.quat).attach_body(
            tool_root, tool_prefix, ""
        )

    # Site "tcp" (load_robot's default) on the given TCP site.
    tcp = spec.site((tool_prefix if tool is not None else prefix) + tcp_site)
    if tcp.name != "tcp":
        tcp.parent.add_site(
            name="tcp", pos=tcp.pos, quat=tcp.quat, size=[0.01] * 3, rgba=[1, 0, 0, 1]
        )
    model = spec.compile()
    jtype = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    joints = [
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        for j in range(model.njnt)
        if int(model.jnt_type[j]) in jtype
    ]
    joints = [n for n in joints if n not in BASE_JOINTS]
    short = [n[len(prefix) :] if n.startswith(prefix) else n for n in joints]
    vmax, gain = _per_joint(qdot_max, short, "qdot_max"), _per_joint(kv, short, "kv")
    fmax = _per_joint(force_max, short, "force_max", finite=False)
    for name, g, v, fm in (  # as models/mobile_lwr4.xml
        ("base_x", 20000.0, 1.0, 4000.0),
        ("base_y", 20000.0, 1.0, 4000.0),
        ("base_yaw", 5000.0, 1.0, 2000.0),
    ):
        _velocity_servo(spec, name, g, v, fm)
    for n, v, g, fm in zip(joints, vmax, gain, fmax):
        _velocity_servo(spec, n, g, v, fm)

    qpos = model.qpos0.copy()
    for n, value in arm_home.items():
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, prefix + n)
        qpos[model.jnt_qposadr[j]] = value
    spec.add_key(name="home", qpos=qpos, ctrl=np.zeros(3 + len(joints)))
    return Mounted(spec, spec.compile(), tuple(joints))


def _arm_home(arm_spec, home):
    """{joint: value} of the arm's home pose (joints of the arm spec, unprefixed)."""
    m = arm_spec.compile()
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)]
    if home is None:
        key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home")
        qpos = m.key_qpos[key] if key >= 0 else m.qpos0
    elif isinstance(home, Mapping):
        unknown = sorted(set(home) - set(names))
        if unknown:
            raise InvalidMount(f"home names unknown joints {unknown}; arm joints: {names}")
        qpos = m.qpos0.copy()
        for n, v in home.items():
            qpos[m.jnt_qposadr[names.index(n)]] = float(v)
    else:
        qpos = _vector(home, m.nq, f"home (the arm's {m.nq} joints {names})")
    return {n: float(qpos[m.jnt_qposadr[j]]) for j, n in enumerate(names)}
