"""The controller's discrete options, as enums: each is checked once, where it is given.

Each member equals its string (``StrEnum``), so ``ControllerConfig(merge="min")`` and
``config.merge == "min"`` keep working; an unknown string raises
:class:`~jaxcollab.errors.InvalidConfig` naming the allowed values.
"""

import enum

from jaxcollab.errors import InvalidConfig


class Option(enum.StrEnum):
    """An option: equal to its string, and shown as it (``repr`` too, as in a dict)."""

    def __repr__(self):
        return repr(self.value)


class Merge(Option):
    """How the constraints' ``a`` values merge, Eq. (22)."""

    PRODUCT = "product"  # the paper's: the operator feels each constraint coming
    MIN = "min"


class AxisDistance(Option):
    """Algorithm 1's per-axis distance."""

    PAPER = "paper"  # |dp_i|
    RAY = "ray"  # |dp|^2 / |dp_i|: continuous, for gradient tuning


class DeactivationStart(Option):
    """Where a ramp of Eq. (21) starts."""

    REAL = "real"  # a_r (docs/method.md §7)
    LAST = "last"  # the previous output (an extension: ``a`` stays continuous)


class SingularValues(Option):
    """Each sample's linear algebra (docs/gpu.md)."""

    AUTO = "auto"  # "svd" on the CPU, "jacobi" elsewhere
    JACOBI = "jacobi"  # plain jnp (one-sided Jacobi SVD of J; unrolled Cholesky)
    GRAM = "gram"  # LAPACK/cuSOLVER syevd on the smaller Gram matrix
    SVD = "svd"  # LAPACK/cuSOLVER gesdd


def parse(kind: type[enum.StrEnum], value, name: str):
    """``kind(value)``, or :class:`InvalidConfig` naming ``name`` and the allowed values."""
    try:
        return kind(value)
    except ValueError:
        allowed = ", ".join(repr(m.value) for m in kind)
        raise InvalidConfig(f"{name} must be one of {allowed}, got {value!r}") from None
