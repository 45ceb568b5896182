"""Closed-loop test scenarios shared by the controller tests (kinematic plant)."""

import jax
import jax.numpy as jnp
import numpy as np

import jaxcollab as jc

from helpers import DTYPE


def rollout(robot, params, config, q0, twists, q_base=None):
    """Run ``step`` with q integrated from its own commands (a kinematic plant).

    ``twists`` (n, 6) are base-frame reference twists. Returns the inputs fed at
    each sample and the stacked outputs.
    """
    state = jc.init(robot, params, q0, config)
    q_base = jnp.zeros(robot.base.n, DTYPE) if q_base is None else jnp.asarray(q_base, DTYPE)

    def tick(carry, twist):
        state, q = carry
        inputs = jc.ControllerInputs.create(q, xdot_ref_base=twist, q_base=q_base, robot=robot)
        state, out = jc.step(robot, params, state, inputs, config)
        return (state, q + out.qdot * config.ts), (inputs, out)

    _, (inputs, outs) = jax.lax.scan(
        tick, (state, jnp.asarray(q0, DTYPE)), jnp.asarray(twists, DTYPE)
    )
    return inputs, outs


def out_at(tree, i):
    # Sliced on the host: a device array keeps its host copy, and slicing it there
    # costs nothing, where slicing it on the device dispatches an op per leaf.
    return jax.tree.map(lambda x: np.asarray(np.asarray(x)[i], float), tree)


def extend_then_retract(n, v, t_reverse, axis=0, ts=1e-3):
    """The paper's Sec. IV-A profile: ramp up to ``v`` along ``axis``, reverse later."""
    t = np.arange(n) * ts
    ramp = np.clip(t / 0.5, 0, 1)
    sign = np.where(t < t_reverse, 1.0, -1.0)
    ramp = np.where(t < t_reverse, ramp, np.clip((t - t_reverse) / 0.5, 0, 1))
    twists = np.zeros((n, 6))
    twists[:, axis] = v * sign * ramp
    return twists
