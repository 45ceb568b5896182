"""Every exception jaxcollab raises for misuse: one type per kind, raised on the host.

Each is a ``ValueError``, so ``except ValueError`` keeps working. The same misuse raises
the same type from every entry point (Python API, CLI, study files).
"""


class InvalidParams(ValueError):
    """Parameters outside the ranges or orderings the paper assumes (see ``BOUNDS``)."""


class InvalidConfig(ValueError):
    """A controller configuration that names an unknown option."""


class InvalidModel(ValueError):
    """An MJCF model, or a constraint object, the controller cannot use."""


class InvalidInputs(ValueError):
    """Controller inputs, an initial state or a reference of the wrong shape or value."""


class InvalidStudy(ValueError):
    """A study file (TOML) with an unknown section or key, or a bad value."""


class UnknownExperiment(InvalidParams, InvalidConfig):
    """A name that is not one of the paper's experiments (``jaxcollab.presets.NAMES``).

    Both an :class:`InvalidParams` and an :class:`InvalidConfig`, since
    ``ControllerParams.paper`` and ``ControllerConfig.paper`` both take the name.
    """


class RulesMismatch(UserWarning):
    """Parameters loaded under other controller rules than those they were saved with."""
