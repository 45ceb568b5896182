"""jaxcollab: the comanipulation controller of Navarro et al. (IROS 2017) in JAX."""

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
