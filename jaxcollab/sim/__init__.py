"""Closed-loop simulation: plants (kinematic, MuJoCo MJX), simulated operators, rollouts."""

from jaxcollab.sim import operators
from jaxcollab.sim.plants import KinematicPlant, MjxPlant, Plant, base_twist_world
from jaxcollab.sim.rollout import HandGains, Scenario, Trajectory, hand_wrench, make_rollout

__all__ = [
    "HandGains",
    "KinematicPlant",
    "MjxPlant",
    "Plant",
    "Scenario",
    "Trajectory",
    "base_twist_world",
    "hand_wrench",
    "make_rollout",
    "operators",
]
