"""Plants a rollout can step, behind one :class:`Plant` protocol.

- :class:`KinematicPlant` integrates the commanded joint and base velocities (the
  paper's Sec. IV-A simulations); cheap and differentiable.
- :class:`MjxPlant` steps the MJCF model with ``mjx.step``: the arm's joints tracking
  the integrated velocity command (the LWR's joint interface), the base's velocity
  servos, gravity, and the operator's wrench applied at the TCP (``xfrc_applied``).
"""

import copy
import dataclasses
from typing import ClassVar, NamedTuple, Protocol, runtime_checkable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxcollab import mjcf, spatial
from jaxcollab.errors import InvalidConfig
from jaxcollab.robot import Robot
from jaxcollab.sim._mjx import mjx


def base_twist_world(q_base, xdot_base):
    """The base's body-frame command (vx, vy, wz) as world rates of (x, y, yaw)."""
    c, s = jnp.cos(q_base[2]), jnp.sin(q_base[2])
    vx, vy, wz = xdot_base
    return jnp.stack([c * vx - s * vy, s * vx + c * vy, wz])


@runtime_checkable
class Plant(Protocol):
    """What a rollout steps: any object with these four methods (all traceable).

    A plant's state is any pytree. The rollout calls, per sample of ``ts`` seconds:
    ``observe`` (the joints the controller measures) and ``rates`` (how fast they
    moved over the last sample: the simulated hand's damper feels the TCP's velocity
    from them), then ``apply`` (the commands and the operator's wrench, for one sample).
    Implementations: :class:`KinematicPlant`
    and :class:`MjxPlant`; write your own (a delay line, a low-level joint servo, an
    identified model) with the same methods. A plant may carry a ``name``, what the
    experiments' summaries record (else its class name).
    """

    def init(self, robot: Robot, q0: jax.Array, q_base0: jax.Array):
        """The plant's state with the arm at ``q0`` and the base at ``q_base0`` (x, y, yaw)."""

    def observe(self, state) -> tuple[jax.Array, jax.Array]:
        """``(q, q_base)``: arm joints (nj,) and base pose (x, y, yaw) in the world."""

    def rates(self, state) -> tuple[jax.Array, jax.Array]:
        """``(qdot, q_base_dot)``: the arm's joint rates and the base pose's world
        rates (x, y, yaw) over the last sample (zero at ``init``)."""

    def apply(self, state, qdot, xdot_base, wrench_world, ts):
        """The state ``ts`` [s] later under joint rates ``qdot`` (nj,), base twist
        ``xdot_base`` (vx, vy, wz) in B, and the operator's ``wrench_world`` (6,)
        (force, torque) at the TCP in world axes."""


@dataclasses.dataclass(frozen=True)
class KinematicPlant:
    """Joint and base positions integrated from the commands (explicit Euler)."""

    name: ClassVar[str] = "kinematic"

    def init(self, robot, q0, q_base0):
        return (q0, q_base0, jnp.zeros_like(q0), jnp.zeros_like(q_base0))

    def observe(self, state):
        return state[:2]

    def rates(self, state):
        return state[2:]

    def apply(self, state, qdot, xdot_base, wrench_world, ts):
        q, q_base = state[:2]
        q_base_dot = base_twist_world(q_base, xdot_base)
        return (q + qdot * ts, q_base + q_base_dot * ts, qdot, q_base_dot)


# [1/s] bandwidth of the arm's joint position loop around its velocity servos: an error
# of 1 mrad asks for 50 mrad/s more (docs/decisions.md, "The MJX plant's joints").
POSITION_GAIN = 50.0


class MjxState(NamedTuple):
    """What :class:`MjxPlant` carries from sample to sample."""

    data: mjx.Data  # the simulation
    q_ref: jax.Array  # (nj,) the arm's joint setpoints: the velocity commands integrated


class MjxPlant:
    """The MJCF model stepped by MJX, driven through its velocity actuators.

    The arm takes joint velocities as the LWR's joint interface does: it integrates them
    into joint setpoints ``q_ref`` and its joints track those, each velocity servo
    commanded ``qdot + position_gain (q_ref - q)``, so the arm keeps its posture under the
    hand's wrench instead of drifting at ``torque / kv``. The base's servos take the
    base twist as they are.

    Args:
        model: the ``mujoco.MjModel`` the robot was loaded from.
        robot: its :class:`Robot` (joint names, TCP site).
        joint_limits: keep the arm's joint-limit constraint rows. Off, the model has
            no constraint rows at all: faster, and reverse-mode gradients work (MJX's
            solver loop does not differentiate once it iterates).
        dtype: float dtype of the MJX model and data (default: JAX's default).
        position_gain: that loop's gain [1/s]; 0: velocity servos alone.
    """

    name = "mjx"

    def __init__(
        self,
        model: mujoco.MjModel,
        robot: Robot,
        *,
        joint_limits=True,
        dtype=None,
        position_gain=POSITION_GAIN,
    ):
        m = copy.copy(model)  # edited below; the caller's model stays as it is
        self.at = at = mjcf.bind(m, robot, "MjxPlant")
        if not joint_limits:
            m.jnt_limited[m.dof_jntid[at.arm_qvel]] = 0
        self.model = m
        if not position_gain >= 0:
            raise InvalidConfig(f"position_gain must be >= 0 [1/s], got {position_gain}")
        self.position_gain = float(position_gain)
        # Setpoints stay within the joint limits, as the robot's own do.
        self.q_lo = np.where(robot.limited, robot.q_lo, -np.inf)
        self.q_hi = np.where(robot.limited, robot.q_hi, np.inf)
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
        qpos = d.qpos.at[self.at.arm_qpos].set(q0).at[self.at.base_qpos].set(q_base0)
        return MjxState(mjx.forward(self.mx, d.replace(qpos=qpos)), jnp.asarray(q0, d.qpos.dtype))

    def observe(self, state):
        d = state.data
        return d.qpos[self.at.arm_qpos], d.qpos[self.at.base_qpos]

    def rates(self, state):
        """The joints' velocities, which the integrator advanced the positions by
        over the last step (the base's slides and yaw hinge: world rates). One
        ``mjx.step`` per sample: the rollout's ``ts`` is the model's timestep."""
        d = state.data
        return d.qvel[self.at.arm_qvel], d.qvel[self.at.base_qvel]

    def arm_ctrl(self, q_ref, q, qdot):
        """The arm servos' velocity commands: ``qdot`` plus the position loop's share."""
        return qdot + self.position_gain * (q_ref - q)

    def apply(self, state, qdot, xdot_base, wrench_world, ts):
        d, q_ref = state
        at = self.at
        q_base = d.qpos[at.base_qpos]
        ctrl = d.ctrl.at[at.arm_act].set(self.arm_ctrl(q_ref, d.qpos[at.arm_qpos], qdot))
        if at.base_act.size:
            ctrl = ctrl.at[at.base_act].set(base_twist_world(q_base, xdot_base))
        # xfrc_applied acts at the body's centre of mass: move the TCP wrench there.
        f, tau = wrench_world[:3], wrench_world[3:]
        tau = tau + jnp.cross(d.site_xpos[at.tcp_site] - d.xipos[at.tcp_body], f)
        xfrc = jnp.zeros_like(d.xfrc_applied).at[at.tcp_body].set(jnp.concatenate([f, tau]))
        lo, hi = (jnp.asarray(x, q_ref.dtype) for x in (self.q_lo, self.q_hi))
        q_ref = jnp.clip(q_ref + qdot * ts, lo, hi)
        with jax.numpy_rank_promotion("allow"):  # MJX relies on implicit rank promotion
            return MjxState(mjx.step(self.mx, d.replace(ctrl=ctrl, xfrc_applied=xfrc)), q_ref)
