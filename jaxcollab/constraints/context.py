"""What every constraint module reads, and the interface each one implements."""

from typing import NamedTuple, Protocol

import jax

from jaxcollab.geometry import Contact  # noqa: F401  (re-exported for constraint modules)
from jaxcollab.params import ControllerParams
from jaxcollab.robot import Robot


class Context(NamedTuple):
    """One arm configuration (real or virtual, Eq. 18) as the constraints see it."""

    robot: Robot
    params: ControllerParams
    q: jax.Array  # (nj,) arm joints
    p: jax.Array  # (3,) TCP position in B [m]
    R: jax.Array  # (3, 3) TCP orientation in B
    J: jax.Array  # (6, nj) TCP Jacobian in B
    sigma: jax.Array  # (6,) singular values of J, descending
    lambda2: jax.Array  # () DLS damping, Eq. (9)
    objects: tuple  # constraint objects in B (jaxcollab.geometry)
    R_ref: jax.Array  # (3, 3) reference TCP orientation θ* in B, Eq. (17)
    axis_distance: str  # Algorithm 1's per-axis distance rule (ControllerConfig)


class Constraint(Protocol):
    """A constraint module: ``NAME`` and three pure functions (docs/constraints.md).

    - ``measure(ctx) -> Measure``: the constraint's measure (a NamedTuple of arrays).
    - ``values(params, meas) -> (6,)``: its ``a_c`` per direction, in [0, 1] (Eqs. 11-17).
    - ``order(params, meas, a) -> (6,)``: what Eq. (21) compares between the real and
      the virtual arm: ``a`` where ``a > 0``; where ``a`` saturates at 0, a value <= 0
      that grows as the arm leaves the locked zone (so that leaving it is seen).
    """

    NAME: str

    def measure(self, ctx: Context): ...

    def values(self, params: ControllerParams, meas) -> jax.Array: ...

    def order(self, params: ControllerParams, meas, a: jax.Array) -> jax.Array: ...
