"""The constraints of Sec. III, one class each, and their merge (Eq. 22).

Each is a :class:`~jaxcollab.constraints.context.Constraint`: a frozen dataclass that
owns its measure, its values, its thresholds (``Params``: defaults and bounds), its
diagnostics and its plot labels. ``ControllerConfig.constraints`` holds instances;
a name of a built-in stands for its default instance (:func:`resolve`). A new
constraint is one module and one entry in a config (docs/constraints.md).
"""

from jaxcollab.constraints.angular import Angular
from jaxcollab.constraints.context import Constraint, Context
from jaxcollab.constraints.distance import Distance
from jaxcollab.constraints.manipulability import Manipulability
from jaxcollab.constraints.merge import merge
from jaxcollab.constraints.singularity import Singularity
from jaxcollab.errors import InvalidConfig

#: The built-in constraints, default instances, in the paper's order: the one list of them.
BUILTINS = (Singularity(), Manipulability(), Distance(), Angular())
NAMES = tuple(c.name for c in BUILTINS)


def resolve(constraints) -> tuple[Constraint, ...]:
    """``constraints`` as instances: each a :class:`Constraint`, or the name of a built-in
    (TOML study files, the command line and parameter files name them); distinct names.

    Raises:
        InvalidConfig: an unknown name, something else, or a name given twice.
    """
    if isinstance(constraints, str | Constraint):
        constraints = (constraints,)
    by_name = {c.name: c for c in BUILTINS}
    out = [by_name.get(c, c) if isinstance(c, str) else c for c in constraints]
    names = [getattr(c, "name", c) for c in out]
    if not all(isinstance(c, Constraint) for c in out) or len(set(names)) != len(names):
        raise InvalidConfig(
            f"constraints must be distinct names of built-ins ({', '.join(NAMES)}) or "
            f"jaxcollab.constraints.Constraint instances, got {tuple(names)}"
        )
    return tuple(out)


def with_builtins(constraints) -> tuple[Constraint, ...]:
    """The built-ins, then those of ``constraints`` that are not one of them (by name):
    the set whose parameters a study or a parameter file holds, so that values of
    built-ins outside the config still load."""
    extra = tuple(c for c in resolve(constraints) if c.name not in NAMES)
    return BUILTINS + extra


__all__ = [
    "BUILTINS",
    "NAMES",
    "Angular",
    "Constraint",
    "Context",
    "Distance",
    "Manipulability",
    "Singularity",
    "merge",
    "resolve",
    "with_builtins",
]
