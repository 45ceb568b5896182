"""Closed-loop simulation: operator, controller and plant, scanned over time.

The plant is any :class:`jaxcollab.sim.plants.Plant`. The base command is held for
``base_period`` (the paper's base took one every 25 ms).
"""

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxcollab import controller, dls, kinematics, linalg, spatial
from jaxcollab.config import ControllerConfig
from jaxcollab.errors import InvalidConfig
from jaxcollab.robot import Robot
from jaxcollab.sim.plants import KinematicPlant, Plant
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
    twist_tcp_world: jax.Array  # (n, 6) TCP world twist over the last sample (plant's rates)


def hand_wrench(gains: HandGains, p, R, v, w, p_target, R_target):
    """Spring-damper wrench [f, tau] in the world pulling the TCP toward the target."""
    f = gains.stiffness * (p_target - p) - gains.damping * v
    tau = gains.rot_stiffness * spatial.rotation_vector(R_target @ R.T) - gains.rot_damping * w
    return jnp.concatenate([f, tau])


def make_rollout(
    robot: Robot,
    config: ControllerConfig,
    plant: Plant = KinematicPlant(),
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
    # "auto" decided here, for the backend that runs the rollout (dls.for_backend).
    config = dataclasses.replace(config, singular_values=dls.for_backend(config.singular_values))
    hold = max(1, int(round(base_period / config.ts)))
    missing = [
        m for m in ("init", "observe", "rates", "apply") if not callable(getattr(plant, m, None))
    ]
    if missing:
        raise InvalidConfig(
            f"the plant {type(plant).__name__} lacks {', '.join(missing)}: a plant has the "
            "methods of jaxcollab.sim.plants.Plant (rates: the joints' rates over the last "
            "sample, which the simulated hand feels)"
        )
    if checkpoint is not None and not (isinstance(checkpoint, int) and checkpoint > 0):
        raise InvalidConfig(f"checkpoint must be a positive number of samples, got {checkpoint!r}")
    keep = (lambda sample: sample) if record is None else record

    def rollout(params, scenario: Scenario, q0, q_base0):
        dtype = jnp.result_type(q0, float)
        q0 = jnp.asarray(q0, dtype)
        q_base0 = jnp.asarray(q_base0, dtype)
        R_ref = kinematics.tcp_pose(robot, q0)[1]  # Eq. (17)'s reference: the TCP at start
        state = controller.initial_state(R_ref, config, dtype)
        R_tool0 = kinematics.tcp_pose_world(robot, q0, q_base0)[1]
        plant_state = plant.init(robot, q0, q_base0)

        def tick(carry, x):
            k, state, plant_state, base_cmd = carry
            sc, _ = x
            q, q_base = plant.observe(plant_state)
            p, R = kinematics.tcp_pose_world(robot, q, q_base)
            # The hand's damper feels the TCP's velocity from the plant's rates, not from
            # positions 1 ms apart: those cancel to a few digits in float32 (docs/tuning.md).
            twist = kinematics.tcp_twist_world(robot, q, q_base, *plant.rates(plant_state))
            R_target = spatial.rot_z(sc.target_yaw) @ R_tool0
            h_world = hand_wrench(sc.hand, p, R, twist[:3], twist[3:], sc.target_pos, R_target)
            h_tool = jnp.concatenate([R.T @ h_world[:3], R.T @ h_world[3:]])
            inputs = ControllerInputs(q, h_tool, sc.xdot_ref_tool, sc.xdot_ref_base, q_base)
            state, out = controller.step(robot, params, state, inputs, config)
            base_cmd = jnp.where(k % hold == 0, out.xdot_base, base_cmd)  # zero-order hold
            plant_state = plant.apply(plant_state, out.qdot, base_cmd, h_world, config.ts)
            sample = keep(Trajectory(out, q, q_base, h_tool, p, base_cmd, twist))
            return (k + 1, state, plant_state, base_cmd), sample

        carry = (jnp.zeros((), jnp.int32), state, plant_state, jnp.zeros(3, dtype))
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

    rollout = linalg.full_precision(rollout)  # MJX's matmuls too (docs/gpu.md)
    return jax.jit(rollout) if jit else rollout
