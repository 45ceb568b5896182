"""What the controller carries between samples, reads each sample and returns."""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxcollab.deactivation import DeactivationState
from jaxcollab.errors import InvalidConfig, InvalidInputs


class ControllerState(NamedTuple):
    """Carried between samples (``init`` makes it, ``step`` returns the next)."""

    step: jax.Array  # () int32 samples since init; t = step * Ts
    R_ref: jax.Array  # (3, 3) reference orientation θ* of the TCP in B, Eq. (17)
    deactivation: DeactivationState  # (k, 6) ramps of Eq. (21)


class ControllerInputs(NamedTuple):
    """Measurements and references of one sample."""

    q: jax.Array  # (nj,) arm joint positions [rad or m]
    h_ext: jax.Array  # (6,) operator wrench at the TCP, tool frame [N, N m], Eq. (1)
    xdot_ref_tool: jax.Array  # (6,) reference twist, tool frame [m/s, rad/s], Eq. (1)
    xdot_ref_base: jax.Array  # (6,) reference twist, base frame (docs/method.md §2)
    q_base: jax.Array  # (nb,) base joints (x, y, yaw): places world objects in B

    @classmethod
    def create(
        cls, q, *, h_ext=None, xdot_ref_tool=None, xdot_ref_base=None, q_base=None, robot=None
    ):
        """Inputs with zeros for everything not given (dtype follows ``q``).

        Shapes are checked: ``q`` (nj,) (``robot.nj`` if ``robot`` is given), twists
        and wrench (6,), ``q_base`` (nb,) with nb = ``robot.base.n``, or 3.
        """
        q = jnp.asarray(q)
        dtype = jnp.result_type(q, float)
        nb = 3 if robot is None else robot.base.n
        want = {"h_ext": 6, "xdot_ref_tool": 6, "xdot_ref_base": 6, "q_base": nb}
        given = dict(
            h_ext=h_ext, xdot_ref_tool=xdot_ref_tool, xdot_ref_base=xdot_ref_base, q_base=q_base
        )
        if robot is not None and q.shape != (robot.nj,):
            raise InvalidInputs(
                f"q has shape {q.shape}; expected ({robot.nj},) {robot.joint_names}"
            )
        values = {}
        for name, n in want.items():
            x = given[name]
            x = jnp.zeros(n, dtype) if x is None else jnp.asarray(x, dtype)
            if x.shape != (n,):
                raise InvalidInputs(f"{name} has shape {x.shape}; expected ({n},)")
            values[name] = x
        return cls(jnp.asarray(q, dtype), **values)


class Diagnostics(NamedTuple):
    """Every intermediate the paper plots, for analysis (n objects, k constraints)."""

    t: jax.Array  # () time of this sample [s]
    xdot: jax.Array  # (6,) TCP twist in B, Eq. (2)
    xdot_arm: jax.Array  # (6,) arm share, Eq. (3)
    p_tcp: jax.Array  # (3,) TCP position in B [m]
    sigma: jax.Array  # (min(6, nj),) singular values of J
    sigma_m: jax.Array  # () smallest singular value, Eq. (9)
    lambda2: jax.Array  # () damping λ², Eq. (9)
    # {constraint name: its diagnostics}, for the constraints of the config only, e.g.
    # "manipulability": {mu, beta, m} (Eqs. 12-14), "distance": {p_obj, p_sphere,
    # distance, d_axes} (Alg. 1), "singularity": {s, sigma_m, lambda}, "angular": {dtheta}.
    measures: dict
    a_real: jax.Array  # (k, 6) constraint values of the real arm
    a_virt: jax.Array  # (k, 6) constraint values of the virtual arm, Eqs. (18)-(20)
    a_each: jax.Array  # (k, 6) values after deactivation, Eq. (21)
    ramping: jax.Array  # (k, 6) bool: deactivation ramp running
    t_start: jax.Array  # (k, 6) ramp start times [s]
    t_end: jax.Array  # (k, 6) ramp end times [s]
    q_virtual: jax.Array  # (nj,) virtual arm joints, Eq. (18)
    qdot_scale: jax.Array  # () joint velocity-limit scaling in (0, 1]
    base_scale: jax.Array  # () base velocity-limit scaling in (0, 1]
    twist_cmd: jax.Array  # (6,) TCP twist in B the commands give (v, w), docs/safety.md

    def measure(self, constraint: str, key: str):
        """``measures[constraint][key]``, or :class:`~jaxcollab.errors.InvalidConfig`
        saying that the controller's config lacks ``constraint`` (only the constraints
        of ``ControllerConfig.constraints`` are measured)."""
        if constraint not in self.measures:
            raise InvalidConfig(
                f"{key!r} is a diagnostic of the {constraint!r} constraint, which this "
                f"controller's config does not hold (its constraints: "
                f"{tuple(self.measures)}); add {constraint!r} to ControllerConfig.constraints"
            )
        return self.measures[constraint][key]


class ControllerOutputs(NamedTuple):
    """Commands of one sample."""

    qdot: jax.Array  # (nj,) arm joint velocities, Eq. (7) [rad/s or m/s]
    xdot_base: jax.Array  # (3,) base twist (vx, vy, wz) in B, Eqs. (4), (6)
    a: jax.Array  # (6,) diagonal of A, Eqs. (6), (22)
    ok: jax.Array  # () bool: inputs were finite (else all commands are zero)
    diag: Diagnostics
