"""jaxcollab: the comanipulation controller of Navarro et al. (IROS 2017) in JAX."""

import importlib.metadata
import os
import sys


def _cpu_fusion_emitters_flag():
    """On jaxlib 0.5-0.10, XLA's CPU fusion emitters made MJX ~100x slower here (12 ms
    vs 0.1 ms for kinematics): turn them off unless the user decided otherwise. Only
    before jax is imported, and only where the flag exists (jaxlib 0.11 aborts on it)."""
    try:
        major, minor = (int(x) for x in importlib.metadata.version("jaxlib").split(".")[:2])
    except (importlib.metadata.PackageNotFoundError, ValueError):
        return
    flags = os.environ.get("XLA_FLAGS", "")
    if (
        "jax" not in sys.modules
        and "fusion_emitters" not in flags
        and (0, 5) <= (major, minor) < (0, 11)
    ):
        os.environ["XLA_FLAGS"] = (flags + " --xla_cpu_use_fusion_emitters=false").strip()


_cpu_fusion_emitters_flag()

from jaxcollab import constraints, errors, geometry, kinematics, models, options, spatial
from jaxcollab.config import CONSTRAINTS, ControllerConfig
from jaxcollab.controller import init, step
from jaxcollab.errors import (
    InvalidConfig,
    InvalidInputs,
    InvalidModel,
    InvalidParams,
    InvalidStudy,
    RulesMismatch,
    UnknownExperiment,
    UsageError,
)
from jaxcollab.interpolation import quintic
from jaxcollab.kinematics import base_pose, tcp_jacobian, tcp_pose
from jaxcollab.params import ControllerParams, validate
from jaxcollab.robot import Robot, load_robot
from jaxcollab.types import ControllerInputs, ControllerOutputs, ControllerState, Diagnostics

__all__ = [
    "CONSTRAINTS",
    "ControllerConfig",
    "ControllerInputs",
    "ControllerOutputs",
    "ControllerParams",
    "ControllerState",
    "Diagnostics",
    "InvalidConfig",
    "InvalidInputs",
    "InvalidModel",
    "InvalidParams",
    "InvalidStudy",
    "Robot",
    "RulesMismatch",
    "UnknownExperiment",
    "UsageError",
    "base_pose",
    "constraints",
    "errors",
    "geometry",
    "init",
    "kinematics",
    "load_robot",
    "models",
    "options",
    "quintic",
    "spatial",
    "step",
    "tcp_jacobian",
    "tcp_pose",
    "validate",
]
