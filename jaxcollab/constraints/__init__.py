"""The constraints of Sec. III, one module each, and their merge (Eq. 22).

Each module implements :class:`~jaxcollab.constraints.context.Constraint`; the
controller evaluates those named in ``ControllerConfig.constraints``. Adding one is a
new module and one line in :data:`REGISTRY` (docs/constraints.md).
"""

from jaxcollab.constraints import angular, distance, manipulability, singularity
from jaxcollab.constraints.context import Constraint, Context
from jaxcollab.constraints.merge import merge

#: Every constraint by name, in the paper's order.
REGISTRY = {c.NAME: c for c in (singularity, manipulability, distance, angular)}

__all__ = [
    "REGISTRY",
    "Constraint",
    "Context",
    "angular",
    "distance",
    "manipulability",
    "merge",
    "singularity",
]
