"""jaxcollab: the comanipulation controller of Navarro et al. (IROS 2017) in JAX."""

import os
import sys

# On CPU, XLA's fusion emitters (default since jax 0.5) made MJX ~100x slower here
# (12 ms vs 0.1 ms for kinematics). Turn them off unless the user decided otherwise;
# this only takes effect if jax has not been imported yet.
if "jax" not in sys.modules and "fusion_emitters" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "") + " --xla_cpu_use_fusion_emitters=false"
    ).strip()

from jaxcollab import constraints, geometry, kinematics, spatial
from jaxcollab.config import CONSTRAINTS, ControllerConfig, InvalidConfig
from jaxcollab.controller import init, step
from jaxcollab.interpolation import quintic
from jaxcollab.kinematics import base_pose, tcp_jacobian, tcp_pose
from jaxcollab.params import ControllerParams, InvalidParams, validate
from jaxcollab.robot import InvalidModel, Robot, load_robot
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
    "InvalidModel",
    "InvalidParams",
    "Robot",
    "base_pose",
    "constraints",
    "geometry",
    "init",
    "kinematics",
    "load_robot",
    "quintic",
    "spatial",
    "step",
    "tcp_jacobian",
    "tcp_pose",
    "validate",
]
