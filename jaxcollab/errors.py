"""Every exception jaxcollab raises, in one place: one type per kind of misuse.

A misuse (a bad value, file, name or shape given at a boundary) raises a subclass of
:class:`UsageError`, itself a ``ValueError`` so ``except ValueError`` keeps working. The
same misuse raises the same type from every entry point (Python API, CLI, study files,
the robot's bridge). Messages name where the value came from and what is allowed:
``FILE: KEY: what is wrong; what is allowed``. The command line prints them as one line
(``jaxcollab: error: ...``, exit status 2).

An environment that lacks something (a display, an OpenGL context) raises a subclass of
:class:`Unavailable`, a ``RuntimeError``.
"""

from pathlib import Path

import jax
import jax.numpy as jnp


class UsageError(ValueError):
    """Any misuse of jaxcollab: the message says what is wrong and what is allowed."""


class InvalidParams(UsageError):
    """Parameters outside the ranges or orderings the paper assumes (see ``BOUNDS``),
    of the wrong type or shape, or a parameter file that cannot be read."""


class InvalidSafetyParams(InvalidParams):
    """Safety limits (``jaxcollab.safety``) out of range, of the wrong shape, or unknown."""


class InvalidConfig(UsageError):
    """A controller configuration (or an option of a function) that names an unknown
    option or holds a value out of range."""


class InvalidModel(UsageError):
    """An MJCF model, or a constraint object, the controller cannot use."""


class InvalidMount(InvalidModel):
    """An arm, tool or mounting pose ``jaxcollab.tools.mounting.mount`` cannot use."""


class InvalidInputs(UsageError):
    """Controller inputs, an initial state, a scenario or a reference of the wrong shape
    or value."""


class InvalidStudy(UsageError):
    """A study file (TOML) with an unknown section or key, or a bad value."""


class UnknownExperiment(InvalidParams, InvalidConfig):
    """A name that is not one of the paper's experiments (``jaxcollab.presets.NAMES``).

    Both an :class:`InvalidParams` and an :class:`InvalidConfig`, since
    ``ControllerParams.paper`` and ``ControllerConfig.paper`` both take the name.
    """


class Unavailable(RuntimeError):
    """Something this environment lacks (the message says what to install or use)."""


class NoDisplay(Unavailable):
    """The viewer needs a screen (the message says what to use instead)."""


class RendererUnavailable(Unavailable):
    """No OpenGL context for offscreen rendering (the message says why)."""


class RulesMismatch(UserWarning):
    """Parameters loaded under other controller rules than those they were saved with."""


def read_file(path, parse, fmt: str, what: str, error: type[UsageError]):
    """``parse(text of path)``; a file that cannot be read or parsed raises ``error`` as
    ``FILE: cannot read WHAT: why`` (``parse`` raises a ``ValueError`` on text that is
    not ``fmt``, as ``json.loads`` and ``tomllib.loads`` do)."""
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise error(f"{path}: cannot read {what}: {e.strerror or e}") from None
    try:
        return parse(text)
    except ValueError as e:
        raise error(f"{path}: cannot read {what}: not {fmt} ({e})") from None


def available_dtype(dtype, error: type[UsageError], hint: str = ""):
    """``dtype`` as JAX holds it (``None`` or Python's ``float``: JAX's default float). A
    64-bit one with JAX's float64 off raises ``error``: JAX would truncate it silently."""
    if dtype is None or dtype is float:
        return jnp.dtype(jnp.result_type(float))
    dtype = jnp.dtype(dtype)
    if jax.dtypes.canonicalize_dtype(dtype) != dtype:
        raise error(
            f"dtype {dtype} needs JAX's float64 (64-bit types): set JAX_ENABLE_X64=1 or call "
            f"jax.config.update('jax_enable_x64', True) first{hint}"
        )
    return dtype
