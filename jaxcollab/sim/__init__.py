"""Closed-loop simulation: plants (kinematic, MuJoCo MJX), simulated operators, rollouts."""

from jaxcollab.sim import operators
from jaxcollab.sim.rollout import (
    HandGains,
    KinematicPlant,
    MjxPlant,
    Scenario,
    Trajectory,
    base_twist_world,
    hand_wrench,
    make_rollout,
)

__all__ = [
    "HandGains",
    "KinematicPlant",
    "MjxPlant",
    "Scenario",
    "Trajectory",
    "base_twist_world",
    "hand_wrench",
    "make_rollout",
    "operators",
]
