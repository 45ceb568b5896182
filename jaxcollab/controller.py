"""The comanipulation controller: one sample of Secs. II-III, equation by equation."""

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollab import (
    damping,
    deactivation,
    dls,
    geometry,
    kinematics,
    linalg,
    redundancy,
    safety,
    spatial,
)
from jaxcollab.config import ControllerConfig
from jaxcollab.constraints import Context, merge
from jaxcollab.errors import InvalidConfig, InvalidInputs
from jaxcollab.params import ControllerParams, admissible, validate
from jaxcollab.robot import Robot
from jaxcollab.types import ControllerInputs, ControllerOutputs, ControllerState, Diagnostics


class _Measures(NamedTuple):
    sigma: jax.Array  # (6,) singular values of J
    lambda2: jax.Array  # () DLS damping, Eq. (9)
    each: dict  # {constraint name: its Measure}, the constraints of the config


def constraint_values(robot, params, q, kin, objects, R_ref, config):
    """The measures, the (k, 6) values and the Eq. (21) orders of the constraints in
    ``config.constraints``, and only those (docs/method.md §6-§7)."""
    sigma = dls.singular_values(kin.J, config.singular_values)
    lambda2 = dls.damping_factor(params.dls, sigma[-1])  # Eq. (9)
    ctx = Context(
        robot, params, q, kin.p, kin.R, kin.J, sigma, lambda2, objects, R_ref, config.axis_distance
    )
    each, a, rank = {}, [], []
    for c in config.constraints:
        p = params.constraints[c.name]
        each[c.name] = c.measure(ctx, p)
        a.append(c.values(p, each[c.name]))
        rank.append(c.order(p, each[c.name], a[-1]))
    zeros = jnp.zeros((0, 6), kin.p.dtype)
    stack = lambda xs: jnp.stack(xs) if xs else zeros
    return stack(a), stack(rank), _Measures(sigma, lambda2, each)


def init(
    robot: Robot,
    params: ControllerParams,
    q0,
    config: ControllerConfig = ControllerConfig(),
    *,
    R_ref=None,
) -> ControllerState:
    """Validate on the host and make the first state.

    Args:
        robot: from :func:`jaxcollab.load_robot`.
        params: validated here (raises :class:`jaxcollab.InvalidParams`).
        q0: arm joints at start; the TCP orientation there is θ* unless ``R_ref``.
        config: the controller's structure.
        R_ref: reference orientation of the TCP in B (3, 3), Eq. (17).
    """
    validate(params)
    _check_params(params, config)
    q0 = np.asarray(q0, dtype=float)
    if q0.shape != (robot.nj,) or not np.all(np.isfinite(q0)):
        raise InvalidInputs(
            f"q0 must be {robot.nj} finite joint positions {robot.joint_names}, got {q0}"
        )
    dtype = jnp.asarray(params.dls.eps).dtype
    if R_ref is None:
        R_ref = kinematics.tcp_pose(robot, jnp.asarray(q0))[1]
    R_ref = np.asarray(R_ref, dtype=float)
    if (
        R_ref.shape != (3, 3)
        or not np.allclose(R_ref @ R_ref.T, np.eye(3), atol=1e-6)
        or np.linalg.det(R_ref) < 0
    ):
        raise InvalidInputs(f"R_ref must be a 3x3 rotation matrix, got {R_ref}")
    return initial_state(R_ref, config, dtype)


def initial_state(R_ref, config: ControllerConfig, dtype=None) -> ControllerState:
    """The state at t = 0 for reference orientation ``R_ref``; traceable (no checks)."""
    return ControllerState(
        step=jnp.zeros((), jnp.int32),
        R_ref=jnp.asarray(R_ref, dtype),
        deactivation=deactivation.init(len(config.constraints), dtype),
    )


def _check_params(params, config):
    """Every constraint of the config has its parameters (a superset is fine)."""
    missing = [n for n in config.names if n not in params.constraints]
    if missing:
        raise InvalidConfig(
            f"the config's constraints {config.names} need parameters for {missing}, but the "
            f"parameters hold {tuple(params.constraints)}: make them with "
            "ControllerParams.paper(..., constraints=config.constraints)"
        )


def _check_shapes(robot, params, state, inputs, config):
    """Trace-time checks: a wrong shape would broadcast silently."""
    want = {
        "q": (robot.nj,),
        "h_ext": (6,),
        "xdot_ref_tool": (6,),
        "xdot_ref_base": (6,),
        "q_base": (robot.base.n,),
    }
    for name, shape in want.items():
        got = jnp.shape(getattr(inputs, name))
        if got != shape:
            raise InvalidInputs(f"inputs.{name} has shape {got}; expected {shape}")
    _check_params(params, config)
    k = len(config.constraints)
    if jnp.shape(state.deactivation.a_start) != (k, 6):
        raise InvalidInputs(
            f"state holds {jnp.shape(state.deactivation.a_start)[0]} constraints but config "
            f"has {k} {config.names}: make the state with init(..., config)"
        )


@functools.partial(jax.jit, static_argnames="config")
@linalg.full_precision  # full float32 matmuls whatever the user's default (docs/gpu.md)
def step(
    robot: Robot,
    params: ControllerParams,
    state: ControllerState,
    inputs: ControllerInputs,
    config: ControllerConfig,
) -> tuple[ControllerState, ControllerOutputs]:
    """One controller sample: wrench and references in, joint and base commands out.

    Pure and jitted (``config`` is static). Computes in the dtype of ``inputs.q`` and
    returns the state in the dtypes it came in. A non-finite input, or parameters
    outside their ranges, give zero commands, ``ok = False`` and an unchanged
    deactivation state.
    """
    _check_shapes(robot, params, state, inputs, config)
    dtype = jnp.result_type(inputs.q, float)
    state_in = state
    robot, params, state, inputs = spatial.cast_floats((robot, params, state, inputs), dtype)
    n = state.step
    t = n.astype(dtype) * config.ts
    ok = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in inputs])) & admissible(params)
    # Sanitize first, so nothing downstream ever sees a NaN (values or gradients).
    q = jnp.where(ok, inputs.q, robot.q_home)
    h_ext, xdot_ref_tool, xdot_ref_base, q_base = (jnp.where(ok, x, 0) for x in inputs[1:])

    kin = kinematics.forward(robot, q)  # Eqs. (19)-(20)
    xdot = damping.tcp_twist(params.damping, kin.R, h_ext, xdot_ref_tool, xdot_ref_base)
    p_world_base, R_world_base = kinematics.base_pose(robot, q_base)
    objects = geometry.to_base(robot.objects, R_world_base, p_world_base)
    a_real, rank_real, meas = constraint_values(robot, params, q, kin, objects, state.R_ref, config)
    T = dls.operator(kin.J, meas.lambda2, config.singular_values)  # Eqs. (8)-(9)

    if config.deactivation:
        q_v = deactivation.virtual_joints(q, T(xdot), config.ts)  # Eq. (18)
        kin_v = kinematics.forward(robot, q_v)  # Eqs. (19)-(20)
        a_virt, rank_virt, _ = constraint_values(
            robot, params, q_v, kin_v, objects, state.R_ref, config
        )
        deact, a_each, ramping = deactivation.update(  # Eq. (21)
            params.deactivation,
            state.deactivation,
            a_real,
            a_virt,
            n,
            config.ts,
            start=config.deactivation_start,
            order=(rank_real, rank_virt),
            confirm=deactivation.confirm_samples(config.deactivation_confirm, config.ts),
        )
    else:
        q_v, a_virt, a_each, deact = q, a_real, a_real, state.deactivation
        ramping = jnp.zeros(a_real.shape, bool)

    a = redundancy.selection(merge(a_each, config.merge))  # Eqs. (22), (6)
    xdot_arm, xdot_base = redundancy.split(  # Eqs. (3)-(4)
        a, xdot, kin.p, compensate_base_rotation=config.compensate_base_rotation
    )
    qdot = T(xdot_arm)  # Eq. (7)
    qdot_scale = base_scale = jnp.ones((), dtype)
    if config.limit_velocities:
        qdot, qdot_scale = redundancy.scale_to_limits(qdot, robot.qdot_max)
        xdot_base, base_scale = redundancy.scale_base_to_limits(xdot_base, robot.base_vel_max)
    if config.joint_limits:  # no joint past its position limit (docs/safety.md)
        qdot, _ = safety.scale_to_joint_limits(robot, q, qdot, config.joint_limit_decel, config.ts)
    if config.object_limits:  # the TCP sphere stops at d_min (docs/safety.md)
        radius, d_min = safety.tcp_sphere(params)
        contacts = geometry.contacts(objects, kin.p, radius)
        qdot, _ = safety.scale_to_objects(
            kin.J, qdot, contacts, d_min, config.object_decel, config.ts
        )

    deact = jax.tree.map(lambda new, old: jnp.where(ok, new, old), deact, state.deactivation)
    t_start = deact.n_start.astype(dtype) * config.ts
    diag = Diagnostics(
        t=t,
        xdot=xdot,
        xdot_arm=xdot_arm,
        p_tcp=kin.p,
        sigma=meas.sigma,
        sigma_m=meas.sigma[-1],
        lambda2=meas.lambda2,
        measures={c.name: c.diagnostics(meas.each[c.name]) for c in config.constraints},
        a_real=a_real,
        a_virt=a_virt,
        a_each=a_each,
        ramping=ramping,
        t_start=t_start,
        t_end=t_start + deact.duration,
        q_virtual=q_v,
        qdot_scale=qdot_scale,
        base_scale=base_scale,
        twist_cmd=jnp.where(ok, safety.tcp_twist(kin.J, kin.p, qdot, xdot_base), 0),
    )
    out = ControllerOutputs(
        qdot=jnp.where(ok, qdot, 0),
        xdot_base=jnp.where(ok, xdot_base, 0),
        a=a,
        ok=ok,
        diag=diag,
    )
    new_state = ControllerState(state.step + 1, state.R_ref, deact)
    new_state = jax.tree.map(lambda x, old: x.astype(old.dtype), new_state, state_in)
    return new_state, out
