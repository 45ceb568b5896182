"""Closed-loop simulation: operator, controller and plant, scanned over time.

Two plants behind one interface (``init``, ``observe``, ``apply``):

- :class:`KinematicPlant` integrates the commanded joint and base velocities (the
  paper's Sec. IV-A simulations); cheap and differentiable.
- :class:`MjxPlant` steps the MJCF model with ``mjx.step``: velocity actuators on every
  joint, gravity, and the operator's wrench applied at the TCP (``xfrc_applied``).

The base command is held for ``base_period`` (the paper's base took one every 25 ms).
"""

import copy
import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jaxcollab.sim._mjx import mjx

from jaxcollab import controller, kinematics, spatial
from jaxcollab.config import ControllerConfig
from jaxcollab.robot import Robot
from jaxcollab.types import ControllerInputs, ControllerOutputs


class HandGains(NamedTuple):
    """A spring-damper "hand" pulling the TCP toward a target (Sec. IV-C operator)."""

    stiffness: jax.Array  # () [N/m]; 0 disables the hand
    damping: jax.Array  # () [N s/m]
    rot_stiffness: jax.Array  # () [N m/rad]
    rot_damping: jax.Array  # () [N m s/rad]


class Scenario(NamedTuple):
    """What the operator does at each sample (time-major, ``n`` samples)."""

    xdot_ref_base: jax.Array  # (n, 6) reference twist in B, Eq. (1)-(2)
    xdot_ref_tool: jax.Array  # (n, 6) reference twist in the tool frame
    target_pos: jax.Array  # (n, 3) hand target position in the world [m]
    target_yaw: jax.Array  # (n,) hand target: rotation of the initial TCP about world z
    hand: HandGains


class Trajectory(NamedTuple):
    """A rollout's time series (leading axis: samples)."""

    out: ControllerOutputs  # everything the controller returned
    q: jax.Array  # (n, nj) arm joints when the sample was taken
    q_base: jax.Array  # (n, 3) base pose (x, y, yaw) in the world
    h_ext: jax.Array  # (n, 6) operator wrench at the TCP, tool frame
    p_tcp_world: jax.Array  # (n, 3) TCP position in the world
    base_cmd: jax.Array  # (n, 3) base twist (vx, vy, wz) in B actually applied (held)
    twist_tcp_world: jax.Array  # (n, 6) TCP twist in the world over the previous sample


def base_twist_world(q_base, xdot_base):
    """The base's body-frame command (vx, vy, wz) as world rates of (x, y, yaw)."""
    c, s = jnp.cos(q_base[2]), jnp.sin(q_base[2])
    vx, vy, wz = xdot_base
    return jnp.stack([c * vx - s * vy, s * vx + c * vy, wz])


@dataclasses.dataclass(frozen=True)
class KinematicPlant:
    """Joint and base positions integrated from the commands (explicit Euler)."""

    def init(self, robot, q0, q_base0):
        return (q0, q_base0)

    def observe(self, state):
        return state

    def apply(self, state, qdot, xdot_base, wrench_world, ts):
        q, q_base = state
        return (q + qdot * ts, q_base + base_twist_world(q_base, xdot_base) * ts)


class MjxPlant:
    """The MJCF model stepped by MJX, driven through its velocity actuators.

    Args:
        model: the ``mujoco.MjModel`` the robot was loaded from.
        robot: its :class:`Robot` (joint names, TCP site).
        joint_limits: keep the arm's joint-limit constraint rows. Off, the model has
            no constraint rows at all: faster, and reverse-mode gradients work (MJX's
            solver loop does not differentiate once it iterates).
        dtype: float dtype of the MJX model and data (default: JAX's default).
    """

    def __init__(self, model: mujoco.MjModel, robot: Robot, *, joint_limits=True, dtype=None):
        m = copy.copy(model)  # edited below; the caller's model stays as it is
        jid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)
        arm = [jid(n) for n in robot.joint_names]
        base = [jid(n) for n in robot.base_joint_names]
        if not joint_limits:
            m.jnt_limited[arm] = 0
        self.arm_qpos = np.array(m.jnt_qposadr[arm])
        self.base_qpos = np.array(m.jnt_qposadr[base], dtype=int)
        by_joint = {
            int(m.actuator_trnid[a, 0]): a
            for a in range(m.nu)
            if int(m.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT)
        }
        missing = [robot.joint_names[i] for i, j in enumerate(arm) if j not in by_joint]
        missing += [robot.base_joint_names[i] for i, j in enumerate(base) if j not in by_joint]
        if missing:
            raise ValueError(
                f"joints {missing} have no actuator; MjxPlant drives every arm "
                "and base joint through a velocity actuator"
            )
        self.arm_act = np.array([by_joint[j] for j in arm])
        self.base_act = np.array([by_joint[j] for j in base], dtype=int)
        site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, robot.tcp_site)
        self.tcp_site, self.tcp_body = site, int(m.site_bodyid[site])
        self.model = m
        mx = mjx.put_model(m)
        if dtype is not None:
            mx = spatial.cast_floats(mx, dtype)
        self.mx = mx
        self.dtype = dtype

    def init(self, robot, q0, q_base0):
        with jax.numpy_rank_promotion("allow"):  # MJX relies on implicit rank promotion
            return self._init(q0, q_base0)

    def _init(self, q0, q_base0):
        d = mjx.make_data(self.mx)
        if self.dtype is not None:
            d = spatial.cast_floats(d, self.dtype)
        qpos = d.qpos.at[self.arm_qpos].set(q0).at[self.base_qpos].set(q_base0)
        return mjx.forward(self.mx, d.replace(qpos=qpos))

    def observe(self, d):
        return d.qpos[self.arm_qpos], d.qpos[self.base_qpos]

    def apply(self, d, qdot, xdot_base, wrench_world, ts):
        q_base = d.qpos[self.base_qpos]
        ctrl = d.ctrl.at[self.arm_act].set(qdot)
        if self.base_act.size:
            ctrl = ctrl.at[self.base_act].set(base_twist_world(q_base, xdot_base))
        # xfrc_applied acts at the body's centre of mass: move the TCP wrench there.
        f, tau = wrench_world[:3], wrench_world[3:]
        tau = tau + jnp.cross(d.site_xpos[self.tcp_site] - d.xipos[self.tcp_body], f)
        xfrc = jnp.zeros_like(d.xfrc_applied).at[self.tcp_body].set(jnp.concatenate([f, tau]))
        with jax.numpy_rank_promotion("allow"):  # MJX relies on implicit rank promotion
            return mjx.step(self.mx, d.replace(ctrl=ctrl, xfrc_applied=xfrc))


def hand_wrench(gains: HandGains, p, R, v, w, p_target, R_target):
    """Spring-damper wrench [f, tau] in the world pulling the TCP toward the target."""
    f = gains.stiffness * (p_target - p) - gains.damping * v
    tau = gains.rot_stiffness * spatial.rotation_vector(R_target @ R.T) - gains.rot_damping * w
    return jnp.concatenate([f, tau])


def make_rollout(
    robot: Robot,
    config: ControllerConfig,
    plant=KinematicPlant(),
    *,
    base_period=1e-3,
    record=None,
    checkpoint=None,
    jit=True,
):
    """A jitted closed-loop rollout ``(params, scenario, q0, q_base0) -> Trajectory``.

    Each sample: observe the plant, compute the hand's wrench, one controller
    ``step``, hold the base command for ``base_period`` [s], apply both to the plant.
    ``vmap`` the returned function over parameters, scenarios or initial states; it
    compiles once per structure (robot, config, plant, horizon).

    Args:
        record: ``Trajectory -> pytree`` applied to each sample before it is stored
            (default: keep everything); e.g. :func:`jaxcollab.studies.metrics.record` keeps
            only what the metrics read, so long rollouts store little.
        checkpoint: segment length [samples] for ``jax.checkpoint``: reverse mode
            then stores the carry once per segment and recomputes each segment's
            samples, so memory grows like ``n / L + L`` instead of ``n``
            (``L ~ sqrt(n)`` is best). ``None``: no rematerialization.
        jit: return the function jitted (``False`` to compose it inside your own jit).
    """
    hold = max(1, int(round(base_period / config.ts)))
    if checkpoint is not None and not (isinstance(checkpoint, int) and checkpoint > 0):
        raise ValueError(f"checkpoint must be a positive number of samples, got {checkpoint!r}")
    keep = (lambda sample: sample) if record is None else record

    def rollout(params, scenario: Scenario, q0, q_base0):
        dtype = jnp.result_type(q0, float)
        q0 = jnp.asarray(q0, dtype)
        q_base0 = jnp.asarray(q_base0, dtype)
        p_wb, R_wb = kinematics.base_pose(robot, q_base0)
        p_bt, R_bt = kinematics.tcp_pose(robot, q0)
        R_ref = R_bt  # the reference orientation of Eq. (17): the TCP at start
        state = controller.initial_state(R_ref, config, dtype)
        R_tool0 = R_wb @ R_bt
        plant_state = plant.init(robot, q0, q_base0)

        def tick(carry, x):
            k, state, plant_state, base_cmd, p_prev, R_prev = carry
            sc, _ = x
            q, q_base = plant.observe(plant_state)
            p_wb, R_wb = kinematics.base_pose(robot, q_base)
            p_bt, R_bt = kinematics.tcp_pose(robot, q)
            p, R = p_wb + R_wb @ p_bt, R_wb @ R_bt
            v = (p - p_prev) / config.ts
            w = spatial.rotation_vector(R @ R_prev.T) / config.ts
            R_target = spatial.rot_z(sc.target_yaw) @ R_tool0
            h_world = hand_wrench(sc.hand, p, R, v, w, sc.target_pos, R_target)
            h_tool = jnp.concatenate([R.T @ h_world[:3], R.T @ h_world[3:]])
            inputs = ControllerInputs(q, h_tool, sc.xdot_ref_tool, sc.xdot_ref_base, q_base)
            state, out = controller.step(robot, params, state, inputs, config)
            base_cmd = jnp.where(k % hold == 0, out.xdot_base, base_cmd)  # zero-order hold
            plant_state = plant.apply(plant_state, out.qdot, base_cmd, h_world, config.ts)
            sample = keep(Trajectory(out, q, q_base, h_tool, p, base_cmd, jnp.concatenate([v, w])))
            return (k + 1, state, plant_state, base_cmd, p, R), sample

        p0 = p_wb + R_wb @ p_bt
        carry = (jnp.zeros((), jnp.int32), state, plant_state, jnp.zeros(3, dtype), p0, R_tool0)
        steps = jax.tree.map(lambda x: jnp.asarray(x, dtype), scenario)
        n = steps.xdot_ref_base.shape[0]
        per_step = steps._replace(
            hand=jax.tree.map(lambda g: jnp.broadcast_to(g, (n,)), steps.hand)
        )
        xs = (per_step, jnp.arange(n))
        if checkpoint is None or checkpoint >= n:
            return jax.lax.scan(tick, carry, xs)[1]
        m = n // checkpoint  # whole segments, then the remainder unsegmented
        head = jax.tree.map(lambda x: x[: m * checkpoint].reshape(m, checkpoint, *x.shape[1:]), xs)
        segment = jax.checkpoint(lambda c, x: jax.lax.scan(tick, c, x), prevent_cse=False)
        carry, ys = jax.lax.scan(segment, carry, head)
        ys = jax.tree.map(lambda y: y.reshape(m * checkpoint, *y.shape[2:]), ys)
        _, tail = jax.lax.scan(tick, carry, jax.tree.map(lambda x: x[m * checkpoint :], xs))
        return jax.tree.map(lambda a, b: jnp.concatenate([a, b]), ys, tail)

    return jax.jit(rollout) if jit else rollout
