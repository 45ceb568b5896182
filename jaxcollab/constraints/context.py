"""What every constraint reads (:class:`Context`), and the class each one subclasses."""

from typing import ClassVar, NamedTuple

import jax

from jaxcollab.robot import Robot


class Context(NamedTuple):
    """One arm configuration (real or virtual, Eq. 18) as the constraints see it."""

    robot: Robot
    params: object  # the ControllerParams (core groups: ctx.params.dls, ...)
    q: jax.Array  # (nj,) arm joints
    p: jax.Array  # (3,) TCP position in B [m]
    R: jax.Array  # (3, 3) TCP orientation in B
    J: jax.Array  # (6, nj) TCP Jacobian in B
    sigma: jax.Array  # (6,) singular values of J, descending
    lambda2: jax.Array  # () DLS damping, Eq. (9)
    objects: tuple  # constraint objects in B (jaxcollab.geometry)
    R_ref: jax.Array  # (3, 3) reference TCP orientation θ* in B, Eq. (17)
    axis_distance: str  # Algorithm 1's per-axis distance rule (ControllerConfig)


class Constraint:
    """A constraint of Eq. (22): subclass it as a frozen dataclass (docs/constraints.md).

    The instance is static structure (hashable; its dataclass fields are its options,
    part of ``ControllerConfig``); its thresholds are the leaves of ``Params``, held by
    ``ControllerParams`` under ``name``. Class attributes:

    - ``name``: how configs, parameter files and diagnostics name it.
    - ``Params``: a :func:`jaxcollab.bounds.group` whose fields are
      :func:`jaxcollab.bounds.leaf` (default, bound, unit).
    - ``labels``: ``{series: "label [unit]"}``, what the figures plot (:meth:`series`).
    - ``thresholds``: the leaves (any group's) drawn as lines on that plot.

    Methods (pure; ``p`` is this constraint's ``Params``):

    - ``measure(ctx, p) -> Measure``: its measure (a NamedTuple of arrays).
    - ``values(p, meas) -> (6,)``: its ``a_c`` per direction, in [0, 1] (Eqs. 11-17).
    - ``order(p, meas, a) -> (6,)``: what Eq. (21) compares between the real and the
      virtual arm: ``a`` where ``a > 0``; where ``a`` saturates at 0, a value <= 0 that
      grows as the arm leaves the locked zone (so that leaving it is seen).
    - ``diagnostics(meas) -> {key: array}``: what ``out.diag.measures[name]`` shows.
    """

    name: ClassVar[str]
    Params: ClassVar[type]
    labels: ClassVar[dict] = {}
    thresholds: ClassVar[tuple] = ()

    def measure(self, ctx: Context, p):
        raise NotImplementedError

    def values(self, p, meas) -> jax.Array:
        raise NotImplementedError

    def order(self, p, meas, a: jax.Array) -> jax.Array:
        raise NotImplementedError

    def diagnostics(self, meas) -> dict:
        """Every field of the measure (override to show less, or more)."""
        return dict(meas._asdict())

    def series(self, diag: dict) -> dict:
        """``{key of labels: (n,) series}`` from the diagnostics stacked over samples
        (host arrays), for the figures; by default the diagnostics of those keys."""
        return {k: diag[k] for k in self.labels}
