"""The oracle set up as a jaxcollab controller is: a robot, its parameters and its
config translated into :class:`ReferenceController`'s plain arguments (names, floats,
dicts). It reads their fields only; nothing of jaxcollab computes for the oracle."""

import numpy as np

from jaxcollab.reference.controller import ReferenceController


def object_dicts(robot):
    """The robot's constraint objects (``jaxcollab.geometry`` shapes) as plain dicts:
    ``{"type": "sphere" | "box" | "halfspace" | "capsule", "frame": ..., fields}``."""
    return [
        {
            "type": type(o).__name__.lower(),
            "frame": o.frame,
            **{k: np.asarray(v, float) for k, v in vars(o).items() if k != "frame"},
        }
        for o in robot.objects
    ]


def reference_for(mjcf, robot, params, config, q0):
    """A :class:`ReferenceController` on the model ``mjcf`` (a path or an XML string)
    doing what ``jc.step(robot, params, ..., config)`` does, from joints ``q0``."""
    flat = {k: np.asarray(v, float) for k, v in params.flat().items()}
    axis_tol = float(flat.pop("axis_tol"))
    return ReferenceController(
        mjcf,
        params=flat,
        constraints=config.names,
        tcp_site=robot.tcp_site,
        arm_joints=list(robot.joint_names),
        base_joints=robot.base_joint_names,
        merge=config.merge,
        axis_distance=config.axis_distance,
        axis_tol=axis_tol,
        ts=config.ts,
        compensate_base_rotation=config.compensate_base_rotation,
        limit_velocities=config.limit_velocities,
        deactivation=config.deactivation,
        deactivation_start=config.deactivation_start,
        deactivation_confirm=config.deactivation_confirm,
        joint_limit_decel=config.joint_limit_decel if config.joint_limits else None,
        objects=object_dicts(robot),
        q0=q0,
    )
