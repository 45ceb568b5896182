"""The paper's experiments, one table (docs/method.md §10, docs/experiments.md).

Each :class:`Preset` holds everything one experiment needs: its parameter values (where
they differ from the leaves' defaults, Sec. IV-C's, which each group declares), its
constraint set C, its deactivation rule, its scenario (start pose, reference twist or
simulated hand, duration, base command period) and the instants the paper reports.
``ControllerParams.paper``, ``ControllerConfig.paper``, ``jaxcollab.studies.experiments``,
the CLI and the notebooks all read it; :data:`NAMES` is the one list of names.

Start poses, speeds and the hand's path are ours (the paper gives none of them): chosen
so that each run shows what its figure shows and puts the paper's instants within
0.2 s on both plants (docs/experiments.md says why each value).
"""

import math
from types import MappingProxyType
from typing import NamedTuple

from jaxcollab.errors import UnknownExperiment

# The simulated operator's hand (Sec. IV-C; ours): a spring-damper pulling the TCP.
HAND_GAINS = MappingProxyType(
    dict(
        stiffness=150.0,  # [N/m]
        damping=20.0,  # [N s/m]
        rot_stiffness=10.0,  # [N m/rad]
        rot_damping=1.0,  # [N m s/rad]
    )
)


class Reference(NamedTuple):
    """Sec. IV-A's reference twist: ``speed`` along ``axis`` of B from ``t_start``,
    reversed at ``t_reverse``, stopped at ``t_stop``; each switch a quintic ramp of
    ``ramp`` seconds."""

    axis: int  # 0-5 indexes (vx, vy, vz, wx, wy, wz) of B
    speed: float  # [m/s or rad/s]; negative: first toward the base (IV-A3)
    t_reverse: float  # [s]
    t_start: float = 0.5  # [s]
    ramp: float = 0.5  # [s]
    t_stop: float | None = None  # [s] back to rest from here (None: never)


class Hand(NamedTuple):
    """Sec. IV-C's operator: the hand's target relative to the TCP's start in the world,
    ``(time [s], dx, dy, dz [m], yaw [rad][, duration [s]])``, each move a quintic that
    starts at its time and lasts its duration (default ``ramp``)."""

    waypoints: tuple
    ramp: float
    gains: MappingProxyType = HAND_GAINS


class Preset(NamedTuple):
    """One of the paper's experiments."""

    name: str
    section: str  # of the paper
    figure: str  # of the paper
    constraints: tuple[str, ...]  # the set C of Eq. (22)
    params: MappingProxyType  # leaves by name whose value differs from its default
    scenario: Reference | Hand
    duration: float  # [s]
    direction: int  # the twist component (0-5) the figure plots
    q0: tuple | None = None  # arm's start pose [rad]; None: the model's keyframe "home"
    deactivation_start: str = "real"  # Eq. (21)'s a_start: a_r, the default (method.md §7)
    base_period: float = 1e-3  # [s] the base takes a new command this often
    paper_instants: MappingProxyType = MappingProxyType({})  # [s] what the paper reports


def _deg(*angles):
    return tuple(math.radians(a) for a in angles)


def _preset(name, overrides=(), **fields):
    return Preset(name=name, params=MappingProxyType(dict(overrides)), **fields)


# Sec. IV-C: "[the] base low level controller [...] was only updated every 25 ms".
PAPER_BASE_PERIOD = 25e-3

# The operator's hand path (Sec. IV-C's timeline: events near 12, 30, 38 and 47 s).
# Phase a: local work, drifting forward within the arm's reach. b: one long pull to a
# far area, forward, to the left and turning the tool (the base translates and
# rotates). c: at 29.8 s, back a little (Eq. 21 gives the arm back), local work there.
# d: toward the base body, fast at first, then a slow push with a sideways part (the
# base backs up, the arm still moves sideways). e: away again at 46.8 s (deactivation).
_FAR = (1.25, 0.55)  # [m] the far area, from the TCP's start
_HEADING = 0.45  # [rad] about where the base's heading ends up in phase b


def _from_far(back, side):
    """The far area moved ``back`` [m] toward the base body and ``side`` [m] to its left."""
    c, s = math.cos(_HEADING), math.sin(_HEADING)
    return (_FAR[0] - back * c - side * s, _FAR[1] - back * s + side * c)


OPERATOR_WAYPOINTS = (
    (0.0, 0.0, 0.0, 0.0, 0.0),
    (1.0, 0.08, 0.06, 0.05, 0.0),  # a: local work
    (4.0, 0.2, -0.06, 0.0, 0.0),
    (7.0, 0.34, 0.04, 0.0, 0.05),
    (8.6, 1.5, 0.7, 0.0, 0.6, 21.2),  # b: to the far area, turning the tool
    (29.8, *_from_far(0.2, 0.0), 0.0, 0.6, 2.0),  # c: back a little, local work
    (32.0, *_from_far(0.15, 0.1), 0.05, 0.6, 2.0),
    (35.6, *_from_far(0.55, 0.0), 0.0, 0.6, 2.6),  # d: toward the base body
    (38.2, *_from_far(1.1, 0.15), 0.0, 0.6, 8.6),  # pushing: the base backs up
    (46.8, *_from_far(0.85, 0.15), 0.0, 0.6, 2.0),  # e: away again
)

PRESETS = MappingProxyType(
    {
        p.name: p
        for p in (
            _preset(
                "singularity",
                dict(eps=0.1, lambda_max=0.1),
                section="IV-A1",
                figure="Fig. 2",
                constraints=("singularity",),
                scenario=Reference(axis=0, speed=0.05, t_reverse=9.5),
                duration=18.0,
                direction=0,
                q0=_deg(0, 55, 0, 110, 0, 55, 0),
                paper_instants=MappingProxyType(
                    {"t_activation": 6.65, "t_deactivation_start": 9.75}
                ),
            ),
            _preset(
                "manipulability",
                dict(m_th=0.06, m_min=0.03, alpha=0.2),
                section="IV-A2",
                figure="Fig. 3",
                constraints=("manipulability",),
                scenario=Reference(axis=0, speed=0.1, t_reverse=9.75, t_stop=14.0),
                duration=18.0,
                direction=0,
                paper_instants=MappingProxyType({"t_arm_moves_again": 10.0}),
            ),
            _preset(
                "distance",
                dict(radius=0.15, d_th=0.05, d_min=0.001),
                section="IV-A3",
                figure="Fig. 4",
                constraints=("distance",),
                scenario=Reference(axis=0, speed=-0.1, t_reverse=9.5),
                duration=18.0,
                direction=0,
            ),
            _preset(
                "angular",
                dict(dtheta_th=0.5, dtheta_max=1.0),
                section="IV-A4",
                figure="Fig. 5",
                constraints=("angular",),
                scenario=Reference(axis=5, speed=0.15, t_reverse=9.5),
                duration=18.0,
                direction=5,
            ),
            _preset(
                "operator",
                section="IV-C",
                figure="Figs. 7-8",
                constraints=("singularity", "manipulability", "distance", "angular"),
                scenario=Hand(OPERATOR_WAYPOINTS, ramp=3.0),
                duration=52.0,
                direction=0,
                base_period=PAPER_BASE_PERIOD,
                paper_instants=MappingProxyType(
                    {
                        "t_local_work_end": 12.0,
                        "t_deactivation": 30.0,
                        "t_workspace_constraint": 38.0,
                        "t_workspace_release": 47.0,
                    }
                ),
            ),
        )
    }
)

NAMES = tuple(PRESETS)  # the one list of the paper's experiments


def get(name) -> Preset:
    """The preset ``name``; raises :class:`UnknownExperiment` for any other name."""
    try:
        return PRESETS[name]
    except (KeyError, TypeError):
        raise UnknownExperiment(
            f"unknown experiment {name!r}; expected one of {', '.join(NAMES)}"
        ) from None
