"""The safety layer's limits on the commands (``docs/safety.md``).

- Inside :func:`jaxcollab.step` by default: :func:`scale_to_joint_limits` (no joint
  past its position limit) and, as an option, :func:`scale_to_objects` (the TCP sphere
  stops at ``d_min``). Pure, differentiable, stateless.
- On the hardware path (:mod:`jaxcollab.hardware`, every tick, on what is sent):
  :func:`limit_commands`. First the *target*: velocity limits, the joint and object
  bounds, the speed caps at the TCP and at a set of points (:func:`point_jacobians`),
  zero while held. Then the *rate limiter*, last: the command moves from the last one
  toward the target by at most the acceleration bound, and the position bounds and the
  caps act inside that box as braking-aware constraints, so the acceleration bound
  holds on every command that leaves the process. Its numbers are :class:`SafetyParams`.
"""

import itertools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollab import geometry, kinematics, redundancy
from jaxcollab.errors import InvalidConfig, InvalidSafetyParams, available_dtype
from jaxcollab.robot import Robot


class SafetyParams(NamedTuple):
    """The hardware layer's limits (a pytree of arrays; make it with :meth:`create`)."""

    # what is sent
    qddot_max: jax.Array  # () or (nj,) joint acceleration and stop deceleration [rad/s^2]
    base_acc_max: jax.Array  # (3,) base (vx, vy, wz) acceleration [m/s^2, m/s^2, rad/s^2]
    v_tcp_max: jax.Array  # () TCP linear speed cap [m/s] (ISO 10218-1 reduced speed)
    w_tcp_max: jax.Array  # () TCP angular speed cap [rad/s]
    v_point_max: jax.Array  # () speed cap of every other point below [m/s]
    tool_points: jax.Array  # (k, 3) points of the tool, in the TCP frame [m]
    base_points: jax.Array  # (m, 3) points of the base (its corners), in B [m]
    # the wrench
    force_deadband: jax.Array  # () |f| below this is no push [N]
    torque_deadband: jax.Array  # () |tau| below this is no twist [N m]
    wrench_cutoff: jax.Array  # () first-order low-pass cutoff on the wrench [Hz]
    tare_time: jax.Array  # () the tare's window, robot time at rest and steady [s]
    tare_force_max: jax.Array  # () the largest force bias a first tare accepts [N]
    tare_torque_max: jax.Array  # () the largest torque bias a first tare accepts [N m]
    # what is plausible
    wrench_range: jax.Array  # (6,) the sensor's rated range per axis [N, N m]
    force_rate_max: jax.Array  # () fastest plausible change of a force [N/s]
    torque_rate_max: jax.Array  # () fastest plausible change of a torque [N m/s]
    q_speed_factor: jax.Array  # () a joint moving faster than this x its limit: implausible
    stuck_travel: jax.Array  # () commanded travel of a joint whose q never changed [rad]
    stuck_time: jax.Array  # () a wrench exactly constant this long is stuck [s]
    follow_error_max: jax.Array  # () measured motion minus commanded motion, leaky [rad]
    follow_time: jax.Array  # () the leak's time constant of that difference [s]
    rest_speed: jax.Array  # () a joint slower than this is at rest (for the tare) [rad/s]
    # the stop and the reset
    clear_time: jax.Array  # () a fault must be clear this long before a reset [s]
    manual_reset: jax.Array  # () 1: a stop waits for the hand released, then `resume`; 0: auto

    @classmethod
    def create(cls, dtype=float, robot: Robot | None = None, **overrides) -> "SafetyParams":
        """The defaults of ``docs/safety.md``, with ``overrides``; validated. With
        ``robot``, ``base_points`` defaults to the corners of its base-attached boxes."""
        dtype, values = available_dtype(dtype, InvalidSafetyParams), dict(DEFAULTS) | overrides
        unknown = set(values) - set(cls._fields)
        if unknown:
            raise InvalidSafetyParams(
                f"unknown safety parameters {sorted(unknown)}; expected {cls._fields}"
            )
        if values["base_points"] is None:
            values["base_points"] = np.zeros((0, 3)) if robot is None else base_corners(robot)
        p = cls(**{k: jnp.asarray(values[k], dtype) for k in cls._fields})
        validate(p, robot)
        return p


DEFAULTS = dict(
    qddot_max=10.0,
    base_acc_max=(1.0, 1.0, 2.0),
    v_tcp_max=0.25,
    w_tcp_max=1.0,
    v_point_max=0.25,
    tool_points=((0.0, 0.0, 0.15),),
    base_points=None,
    force_deadband=1.0,
    torque_deadband=0.1,
    wrench_cutoff=30.0,
    tare_time=0.2,
    tare_force_max=10.0,
    tare_torque_max=1.0,
    wrench_range=(250.0, 250.0, 250.0, 25.0, 25.0, 25.0),
    force_rate_max=5000.0,
    torque_rate_max=500.0,
    q_speed_factor=1.5,
    stuck_travel=0.01,
    stuck_time=0.1,
    follow_error_max=0.02,
    follow_time=0.1,
    rest_speed=0.01,
    clear_time=0.05,
    manual_reset=1.0,
)

_POSITIVE = (
    "qddot_max base_acc_max v_tcp_max w_tcp_max v_point_max wrench_cutoff tare_time "
    "wrench_range force_rate_max torque_rate_max stuck_travel stuck_time follow_error_max "
    "follow_time rest_speed"
).split()
_SHAPES = {"base_acc_max": (3,), "wrench_range": (6,)}


def validate(p: SafetyParams, robot: Robot | None = None, joint_limit_decel=None):
    """Raise :class:`InvalidSafetyParams` naming every value out of range (host side).

    With ``robot``, ``qddot_max`` must broadcast to its joints; with
    ``joint_limit_decel`` (``ControllerConfig``), it must exceed it (the rate limiter
    then always has room to follow the joint bound's braking curve, docs/safety.md).
    """
    v = {k: np.asarray(x, float) for k, x in p._asdict().items()}
    bad = [f"{k} must be finite, got {x}" for k, x in v.items() if not np.all(np.isfinite(x))]
    bad += [f"{k} must be > 0, got {v[k]}" for k in _POSITIVE if not np.all(v[k] > 0)]
    nonneg = set(p._fields) - set(_POSITIVE) - {"tool_points", "base_points"}
    bad += [f"{k} must be >= 0, got {v[k]}" for k in sorted(nonneg) if not np.all(v[k] >= 0)]
    if not v["q_speed_factor"] >= 1:
        bad.append(f"q_speed_factor must be >= 1, got {v['q_speed_factor']}")
    if v["manual_reset"] not in (0.0, 1.0):
        bad.append(f"manual_reset must be 0 or 1, got {v['manual_reset']}")
    for k in ("tool_points", "base_points"):
        if v[k].ndim != 2 or v[k].shape[1] != 3:
            bad.append(f"{k} must have shape (k, 3), got {v[k].shape}")
    for k, x in v.items():
        want = _SHAPES.get(k, () if k not in ("qddot_max", "tool_points", "base_points") else None)
        if want is not None and x.shape != want:
            bad.append(f"{k} must have shape {want}, got {x.shape}")
    nj = None if robot is None else robot.nj
    if v["qddot_max"].shape not in ((), (nj,)):
        bad.append(f"qddot_max must be a scalar or ({nj},), got shape {v['qddot_max'].shape}")
    elif joint_limit_decel is not None and np.any(v["qddot_max"] <= joint_limit_decel):
        bad.append(
            f"qddot_max {v['qddot_max']} must be > ControllerConfig.joint_limit_decel "
            f"{joint_limit_decel}"
        )
    if bad:
        raise InvalidSafetyParams("; ".join(bad))


def base_corners(robot: Robot) -> np.ndarray:
    """The corners (8 each) of the robot's base-attached boxes, in B (m, 3)."""
    corners = [
        np.asarray(o.center) + np.asarray(o.R) @ (np.array(s) * np.asarray(o.half_size))
        for o in robot.objects
        if isinstance(o, geometry.Box) and o.frame == "base"
        for s in itertools.product((-1.0, 1.0), repeat=3)
    ]
    return np.reshape(np.asarray(corners, float), (-1, 3))


# -- position bounds (inside jc.step; again on the hardware path) ------------------------


def approach_bound(gap, decel, ts):
    """The speed at which a gap to a limit ([m] or [rad]) can still close to 0 braking at
    ``decel``, and one sample at which does not overshoot: ``max(0, min(sqrt(2 a g),
    g / Ts))``; 0 where the gap is closed, finite gradients at ``g = 0``."""
    tiny = jnp.finfo(jnp.result_type(gap, float)).tiny ** 0.5
    brake = jnp.sqrt(2 * decel * jnp.maximum(gap, tiny))
    return jnp.maximum(jnp.minimum(brake, gap / ts), 0)


def joint_velocity_bounds(q, q_lo, q_hi, limited, decel, ts):
    r"""Per-joint velocity bounds that keep ``q`` inside ``[q_lo, q_hi]``.

    .. math:: \dot q_i \le \max(0, \min(\sqrt{2 a (q^+_i - q_i)}, (q^+_i - q_i)/T_s))

    and the mirror bound below: the braking curve of deceleration ``a = decel``, and
    the one-sample bound (one sample at that speed lands on the limit). Past a limit
    the bound is 0 outward (the joint may only come back). Unlimited joints get
    ``±inf``. The square root is taken of at least a tiny distance, so its gradient
    stays finite at the limit (where the one-sample bound is the smaller anyway).
    """
    free = limited == 0
    return (
        jnp.where(free, -jnp.inf, -approach_bound(q - q_lo, decel, ts)),
        jnp.where(free, jnp.inf, approach_bound(q_hi - q, decel, ts)),
    )


def _ratio_scale(x, lo, hi):
    """The largest ``s`` in [0, 1] with ``lo <= s x <= hi`` where ``lo <= 0 <= hi``; each
    ratio formed only where ``x`` passes its bound (no division by zero, any order)."""
    up, down = x > hi, x < lo
    ratio = jnp.where(up, hi / jnp.where(up, x, 1), jnp.where(down, lo / jnp.where(down, x, 1), 1))
    return jnp.clip(jnp.min(ratio, initial=1), 0, 1)


def scale_to_joint_limits(robot: Robot, q, qdot, decel, ts):
    """``qdot`` scaled uniformly (direction kept) into :func:`joint_velocity_bounds`;
    ``(qdot, scale)`` with ``scale`` in [0, 1].

    Uniform, as the paper's velocity limits: the arm keeps the twist the constraints
    chose (a per-joint clip would turn it, into a locked axis too), and slows as a
    whole near a limit; at a limit it moves only where that joint comes back.
    """
    lo, hi = joint_velocity_bounds(q, robot.q_lo, robot.q_hi, robot.limited, decel, ts)
    scale = _ratio_scale(qdot, lo, hi)
    return qdot * scale, scale


def tcp_sphere(params):
    """``(radius, d_min)`` of the TCP sphere, from the one constraint group of ``params``
    with a ``tcp_sphere()`` hook (the distance constraint's ``Params``), whether or not
    that constraint is in the config: the object bound computes its own contacts."""
    found = [g.tcp_sphere() for g in params.constraints.values() if hasattr(g, "tcp_sphere")]
    if len(found) != 1:
        raise InvalidConfig(
            "object_limits needs one constraint whose parameters give the TCP sphere (a "
            f"tcp_sphere() hook, as distance's); the parameters hold {tuple(params.constraints)}"
        )
    return found[0]


def object_approach(J, contacts, d_min, decel, ts):
    """``(g, allowed)``: the TCP sphere's approach speed toward each object is
    ``g @ qdot`` (normal into the object, the arm's TCP velocity in B), and may be at
    most ``allowed`` (:func:`approach_bound` of its gap to ``d_min``)."""
    return contacts.normal @ J[:3], approach_bound(contacts.distance - d_min, decel, ts)


def scale_to_objects(J, qdot, contacts, d_min, decel, ts):
    """``qdot`` scaled uniformly so the TCP sphere approaches no object faster than
    :func:`approach_bound` of its gap to ``d_min``; ``(qdot, scale)``, scale in [0, 1].

    The paper's distance constraint (Alg. 1, Eq. 16) gives the base an axis as the
    sphere nears an object, but the arm's damped least squares does not track its
    share exactly, so the sphere can still drift past ``d_min`` (4 in 1,000 random
    60 s operators, up to 7 mm into the base body: docs/safety.md). This bound acts
    on the arm's own motion relative to B, which is all of it for objects attached to
    the base; the base's motion toward world objects is not bounded here.
    """
    g, allowed = object_approach(J, contacts, d_min, decel, ts)
    approach = g @ qdot
    over = approach > allowed
    ratio = jnp.where(over, allowed / jnp.where(over, approach, 1), 1)
    scale = jnp.minimum(jnp.min(ratio, initial=1), 1)
    return qdot * scale, scale


def tcp_twist(J, p_base_tcp, qdot, xdot_base):
    """The TCP twist in B (v, w) that arm rates ``qdot`` and base twist (vx, vy, wz)
    produce together (docs/method.md §3: the base's twist moved to the TCP)."""
    vx, vy, wz = xdot_base[0], xdot_base[1], xdot_base[2]
    z = jnp.zeros((), qdot.dtype)
    v_base = jnp.stack([vx - wz * p_base_tcp[1], vy + wz * p_base_tcp[0], z])
    return J @ qdot + jnp.concatenate([v_base, jnp.stack([z, z, wz])])


# -- speeds at points ----------------------------------------------------------------------

#: The caps are aimed this much (relative) below their values, so that the ticks a
#: measurement may be late (up to the watchdog's stale_after) or frozen (until the
#: stuck check stops the arm) do not take a point over its cap as the arm's Jacobian
#: turns under the command (at w_tcp_max, 1 rad/s, a point's velocity turns by 0.5 %
#: in 5 ms; the random-fault sweep saw 1.0006 x the cap with a margin of 0.1 %).
CAP_MARGIN = 0.02


class Points(NamedTuple):
    """The capped points' Jacobians with respect to the whole command (qdot, vx, vy, wz)."""

    A: jax.Array  # (P, 3, nj + 3) linear velocity in B of: the TCP, the tool points,
    # every joint's anchor (the shoulder, the elbow, the wrist), the base points
    Aw: jax.Array  # (3, nj + 3) the TCP's angular velocity in B
    cap: jax.Array  # (P,) each point's linear speed cap [m/s]
    w_cap: jax.Array  # () the TCP's angular speed cap [rad/s]
    J: jax.Array  # (3, nj) the TCP's linear Jacobian (the arm's part of A[0])


def point_jacobians(robot: Robot, p: SafetyParams, q) -> Points:
    """:class:`Points` at arm joints ``q``: a point moved by the arm's first ``n`` joints
    has ``axis_j x (x - anchor_j)`` (hinge) or ``axis_j`` (slide) for ``j < n``; every
    point in B moves with the base by ``(vx - wz y, vy + wz x, 0)``."""
    nj, dtype = robot.nj, jnp.result_type(q, float)
    p_tcp, R, anchors, axes = kinematics.chain_frames(robot.arm, q)
    tool = p_tcp[None] + jnp.asarray(p.tool_points, dtype) @ R.T
    arm_pts = jnp.concatenate([p_tcp[None], tool, anchors])
    moved_by = np.r_[np.full(1 + tool.shape[0], nj), np.arange(nj)]  # joints moving each
    slide = np.asarray(robot.arm.slide, bool)[None, :, None]
    lever = jnp.cross(axes[None], arm_pts[:, None, :] - anchors[None])  # (P, nj, 3)
    lin = (
        jnp.where(slide, axes[None], lever)
        * (np.arange(nj)[None, :] < moved_by[:, None])[..., None]
    )
    pts = jnp.concatenate([arm_pts, jnp.asarray(p.base_points, dtype)])
    z, o = jnp.zeros(pts.shape[0], dtype), jnp.ones(pts.shape[0], dtype)
    base = jnp.stack(
        [
            jnp.stack([o, z, -pts[:, 1]], -1),
            jnp.stack([z, o, pts[:, 0]], -1),
            jnp.zeros((pts.shape[0], 3), dtype),
        ],
        1,
    )  # (P, 3, 3)
    arm = jnp.concatenate(
        [jnp.swapaxes(lin, 1, 2), jnp.zeros((p.base_points.shape[0], 3, nj), dtype)]
    )
    A = jnp.concatenate([arm, base], axis=2)
    ang = jnp.where(slide[0], 0, axes).T  # (3, nj)
    Aw = jnp.concatenate([ang, jnp.asarray([[0, 0, 0], [0, 0, 0], [0, 0, 1]], dtype)], axis=1)
    cap = jnp.concatenate([p.v_tcp_max[None], jnp.broadcast_to(p.v_point_max, (pts.shape[0] - 1,))])
    return Points(A, Aw, cap.astype(dtype), p.w_tcp_max.astype(dtype), A[0, :, :nj])


def point_speeds(pts: Points, c):
    """``(linear speeds (P,), the TCP's angular speed)`` of the command ``c`` (nj + 3)."""
    return jnp.linalg.norm(pts.A @ c, axis=-1), jnp.linalg.norm(pts.Aw @ c)


def cap_scale(pts: Points, c):
    """The largest uniform scale in [0, 1] that brings every point within its cap (less
    :data:`CAP_MARGIN`)."""
    v, w = point_speeds(pts, c)
    caps, speeds = jnp.r_[pts.cap, pts.w_cap[None]] * (1 - CAP_MARGIN), jnp.r_[v, w[None]]
    return _ratio_scale(speeds, -caps, caps)


# -- the commands sent ---------------------------------------------------------------------


def step_max(robot: Robot, p: SafetyParams, ts):
    """The acceleration bound as the largest change of each command per tick (nj + 3)."""
    return jnp.concatenate([jnp.broadcast_to(p.qddot_max, (robot.nj,)), p.base_acc_max]) * ts


def limit_commands(robot, p: SafetyParams, cmd, q, qdot, xdot_base, held, ts, decel, objects=None):
    """The command to send this tick (nj + 3: qdot, then vx, vy, wz), from the last one
    ``cmd`` and the controller's ``qdot``, ``xdot_base`` at measured joints ``q``.

    The target: velocity limits, the joint bound (braking at ``decel``), the object
    bound (``objects = (contacts, d_min, decel)``, or None), the speed caps (uniform
    scalings, each keeping the earlier ones), zero while ``held``. Then the rate
    limiter, last (:func:`rate_limit`): every command within ``step_max`` of ``cmd``.
    """
    pts = point_jacobians(robot, p, q)
    qd, _ = redundancy.scale_to_limits(qdot, robot.qdot_max)
    xb, _ = redundancy.scale_base_to_limits(xdot_base, robot.base_vel_max)
    qd, _ = scale_to_joint_limits(robot, q, qd, decel, ts)
    approach = None
    if objects is not None:
        contacts, d_min, o_decel = objects
        qd, _ = scale_to_objects(pts.J, qd, contacts, d_min, o_decel, ts)
        approach = object_approach(pts.J, contacts, d_min, o_decel, ts)
    target = jnp.concatenate([qd, xb])
    target = target * cap_scale(pts, target)
    target = jnp.where(held | ~jnp.all(jnp.isfinite(target)), 0, target)
    lo, hi = joint_velocity_bounds(q, robot.q_lo, robot.q_hi, robot.limited, decel, ts)
    return rate_limit(cmd, target, step_max(robot, p, ts), (lo, hi), approach, pts)


def rate_limit(cmd, target, step, joint_bounds, approach, pts: Points):
    """Move from ``cmd`` toward ``target`` by at most ``step`` per axis, one scale for all
    (the direction is kept), then keep the result inside the box ``cmd ± step`` while
    the position bounds and the caps act as braking-aware constraints within it:

    1. each joint clipped into its bounds where the box reaches them (the joint bound
       brakes at ``decel < qddot_max``, so the box always reaches them from a command
       that was inside them, docs/safety.md);
    2. where an object's approach is still too fast, a blend toward the box corner that
       approaches the worst object least (``approach = (g, allowed)``);
    3. where a point is still over its cap (its Jacobian changed with q), a blend
       toward ``cmd`` shrunk by the bound, which was within the caps.

    The blends stay in the box and inside the joints' bounds, so every command sent
    changes by at most the acceleration bound.
    """
    nj = joint_bounds[0].shape[0]
    delta = target - cmd
    c = cmd + delta / jnp.maximum(1, jnp.max(jnp.abs(delta) / step))
    lo_box, hi_box = cmd - step, cmd + step
    lo = jnp.concatenate([jnp.clip(joint_bounds[0], lo_box[:nj], hi_box[:nj]), lo_box[nj:]])
    hi = jnp.concatenate([jnp.clip(joint_bounds[1], lo_box[:nj], hi_box[:nj]), hi_box[nj:]])
    c = brake_joints(c, lo, hi)
    if approach is not None and approach[0].shape[0]:
        c = brake_objects(c, lo, hi, *approach)
    return brake_caps(c, cmd, lo, hi, step, pts)


def brake_joints(c, lo, hi):
    """Each command into ``[lo, hi]`` (its joint bound within the box)."""
    return jnp.clip(c, lo, hi)


def brake_objects(c, lo, hi, g, allowed):
    """Blend the arm's command toward the corner of ``[lo, hi]`` that approaches the
    worst object least, as little as brings every approach within ``allowed``."""
    nj = g.shape[1]
    arm = c[:nj]
    approach = g @ arm
    over = approach - allowed
    worst = g[jnp.argmax(over)]
    corner = jnp.where(worst > 0, lo[:nj], hi[:nj])
    gain = approach - g @ corner
    t = jnp.where(over > 0, jnp.where(gain > 0, over / jnp.where(gain > 0, gain, 1), 1), 0)
    t = jnp.clip(jnp.max(t), 0, 1)
    return c.at[:nj].set(arm + t * (corner - arm))


def brake_caps(c, cmd, lo, hi, step, pts: Points):
    """Blend ``c`` toward ``cmd`` shrunk uniformly by the bound (clipped into
    ``[lo, hi]``), as little as brings every point within its cap."""
    shrink = jnp.min(jnp.where(cmd != 0, step / jnp.where(cmd != 0, jnp.abs(cmd), 1), jnp.inf))
    r = jnp.clip(cmd * (1 - jnp.minimum(shrink, 1)), lo, hi)
    rows = jnp.concatenate([pts.A, pts.Aw[None]])  # (P + 1, 3, n)
    caps = jnp.concatenate([pts.cap, pts.w_cap[None]]) * (1 - CAP_MARGIN)
    u, w = rows @ c, rows @ (r - c)
    a, b, e = jnp.sum(w * w, -1), 2 * jnp.sum(u * w, -1), jnp.sum(u * u, -1) - caps**2
    disc = b * b - 4 * a * e
    solvable = (a > 0) & (b < 0) & (disc >= 0)
    root = (-b - jnp.sqrt(jnp.where(solvable, disc, 0))) / (2 * jnp.where(solvable, a, 1))
    t = jnp.where(e <= 0, 0, jnp.where(solvable, root, 1))
    t = jnp.clip(jnp.max(t), 0, 1)
    return c + t * (r - c)
