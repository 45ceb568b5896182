"""Metrics of a rollout: what the paper cares about, as differentiable functions.

Intuitiveness (Sec. I, IV-C: the base stays still while the operator works locally),
tracking (the TCP does what the operator asks, Eq. 2), safety margins (Eqs. 9, 14,
Alg. 1, joint limits), smoothness (the base "takes over smoothly", Sec. III) and the
activation/deactivation events (Eqs. 10, 21). Each function reads a
:class:`jaxcollab.sim.Trajectory` (time-major, one sample per ``ts``); :func:`record`
trims a trajectory to what they read. :func:`evaluate` gathers them in :class:`Metrics`.

Gradients: sums and RMS values are smooth; minima pass their gradient to the worst
sample; counts of base starts use a smooth "moving" indicator; the event figures
(``t_activation``, ``n_activations``, ``n_deactivations``) are piecewise constant in the
parameters and carry no gradient (``stop_gradient``): report them, don't tune on them.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxcollab import kinematics, spatial
from jaxcollab.errors import InvalidStudy
from jaxcollab.robot import Robot
from jaxcollab.sim.rollout import Trajectory
from jaxcollab.studies import events as event_defs
from jaxcollab.types import Diagnostics

V_MOVING = 1e-3  # [m/s or rad/s] speed scale of the smooth "base moving" indicator


class Metrics(NamedTuple):
    """Per-rollout figures (scalars unless noted). Lower is better except margins."""

    base_travel: jax.Array  # path length of the base [m]
    base_turn: jax.Array  # total base rotation [rad]
    base_travel_local: jax.Array  # base path length while the operator works locally [m]
    base_share_local: jax.Array  # largest base share 1 - a while the operator works locally [-]
    base_switches: jax.Array  # starts + stops of the base (smooth count) [-]
    tracking_rms: jax.Array  # RMS |v_tcp - v_asked| in the world [m/s]
    tracking_rms_angular: jax.Array  # RMS |w_tcp - w_asked| in the world [rad/s]
    tracking_transport: jax.Array  # RMS |v_tcp - v_asked| outside local work [m/s] (0: none)
    base_jerk_transport: (
        jax.Array
    )  # RMS jerk of the base's commands outside local work [m/s^3, rad/s^3]
    target_gap_rms: jax.Array  # RMS |p_tcp - p_target| to the hand's target [m] (0: none)
    sigma_min: jax.Array  # smallest sigma_m, Eq. (9)
    manipulability_min: jax.Array  # smallest m, Eq. (14) (NaN: no such constraint, NEEDS)
    distance_min: jax.Array  # (n_objects,) smallest TCP-sphere distance, Alg. 1 [m] (or NaN)
    joint_margin: jax.Array  # smallest joint-limit margin, fraction of the range [-]
    base_acc_rms: jax.Array  # RMS base acceleration [m/s^2 and rad/s^2 together]
    base_jerk_rms: jax.Array  # RMS base jerk [m/s^3 and rad/s^3 together]
    arm_jerk_rms: jax.Array  # RMS joint jerk [rad/s^3]
    t_activation: jax.Array  # first activation (studies.events; horizon if none) [s]; no gradient
    n_activations: jax.Array  # activations (studies.events) [-]; no gradient
    n_deactivations: jax.Array  # deactivations (studies.events) [-]; no gradient
    ok: jax.Array  # every sample had valid inputs and parameters (else commands were 0)


_DIAG_KEPT = ("xdot", "sigma_m", "ramping")
#: The metrics that read a constraint's diagnostics, (constraint, key): NaN where the
#: controller's config lacks that constraint (:func:`check_needs` refuses to weight them).
NEEDS = {"manipulability_min": ("manipulability", "m"), "distance_min": ("distance", "distance")}


def check_needs(names, config):
    """Raise :class:`InvalidStudy` if one of the metrics ``names`` reads the diagnostics
    of a constraint that ``config`` does not hold (it would be NaN)."""
    for name in names:
        c = NEEDS.get(name, (None,))[0]
        if c is not None and c not in config.names:
            raise InvalidStudy(
                f"metric {name} reads the {c!r} constraint's diagnostics, but the controller's "
                f"config holds no {c!r} (its constraints: {config.names}); add it or drop {name}"
            )


def _smallest(diag, name, shape, dtype):
    """The smallest value of metric ``name``'s diagnostic over the samples, or NaN."""
    c, key = NEEDS[name]
    if c not in diag.measures:
        return jnp.full(shape, jnp.nan, dtype)
    x = diag.measures[c][key]
    return jnp.min(x, axis=0) if shape else jnp.min(x)


def record(traj: Trajectory) -> Trajectory:
    """Keep only what the metrics read (pass as ``make_rollout(record=...)``)."""
    d = traj.out.diag
    diag = Diagnostics(**{f: getattr(d, f) if f in _DIAG_KEPT else None for f in d._fields})
    kept = {c: {k: d.measures[c][k]} for c, k in NEEDS.values() if c in d.measures}
    diag = diag._replace(measures=kept)
    out = traj.out._replace(diag=diag)
    return traj._replace(out=out, h_ext=None)


def _rms(x, weight=None):
    """RMS of the rows of ``x`` (n, d), weighted per row by ``weight`` (n,) in [0, 1]
    if given (0 where every weight is 0)."""
    sq = jnp.sum(x * x, axis=-1)
    if weight is None:
        return jnp.sqrt(jnp.mean(sq) + 1e-30)
    return jnp.sqrt(jnp.sum(weight * sq) / jnp.maximum(jnp.sum(weight), 1) + 1e-30)


def base_travel(traj: Trajectory, ts, weight=None):
    """Base path length ``ts sum_k w_k |v_xy,k|`` [m] and rotation ``ts sum_k w_k |w_z,k|``
    of the controller's base command (before any hold; the held command the plant
    applies differs by the hold's lag)."""
    v = traj.out.xdot_base
    w = jnp.ones(v.shape[0], v.dtype) if weight is None else weight
    return ts * jnp.sum(w * spatial.safe_norm(v[:, :2])), ts * jnp.sum(w * jnp.abs(v[:, 2]))


def base_switches(traj: Trajectory, v_moving=V_MOVING):
    """How often the base starts or stops: total variation of ``1 - exp(-(|v|/v0)^2)``."""
    v = traj.out.xdot_base
    moving = 1 - jnp.exp(-jnp.sum(v * v, axis=-1) / v_moving**2)
    return jnp.sum(jnp.abs(jnp.diff(moving)))


def tcp_twist_error(robot: Robot, traj: Trajectory):
    """Per sample, the TCP's world twist over the next sample (from the plant's rates,
    recorded by the rollout) minus the twist the operator asks for, ``R_world_base xdot``
    (Eq. 2 in B). Shapes (n-1, 3) x2."""
    R_wb = jax.vmap(lambda qb: kinematics.base_pose(robot, qb)[1])(traj.q_base[:-1])
    xdot = traj.out.diag.xdot[:-1]
    asked = jnp.concatenate(
        [jnp.einsum("nij,nj->ni", R_wb, xdot[:, :3]), jnp.einsum("nij,nj->ni", R_wb, xdot[:, 3:])],
        axis=-1,
    )
    err = traj.twist_tcp_world[1:] - asked
    return err[:, :3], err[:, 3:]


def joint_margin(robot: Robot, q):
    """Smallest distance to a joint limit over samples and limited joints, as a
    fraction of the joint's range (0.5 at mid-range; 0.5 if no joint is limited)."""
    lo, hi, limited = robot.q_lo[None], robot.q_hi[None], robot.limited[None]
    margin = jnp.minimum(q - lo, hi - q) / jnp.where(limited, hi - lo, 1)
    return jnp.min(jnp.where(limited, margin, 0.5))


def smoothness(traj: Trajectory, ts):
    """RMS base acceleration and jerk (of the controller's base command, before any
    hold) and RMS joint jerk, by finite differences."""
    vb, qdot = traj.out.xdot_base, traj.out.qdot
    acc = jnp.diff(vb, axis=0) / ts
    jerk = jnp.diff(vb, 2, axis=0) / ts**2
    arm_jerk = jnp.diff(qdot, 2, axis=0) / ts**2
    return _rms(acc), _rms(jerk), _rms(arm_jerk)


def base_jerk(traj: Trajectory, ts, hold=1, weight=None):
    """RMS jerk of the commands the base takes, at the rate it takes them (one every
    ``hold`` samples: the paper's base, every 25 ms), by finite differences of those
    commands; weighted per command by ``weight`` (n,) if given. At that rate the
    figure measures the take-over itself, not the steps of the hold seen at 1 kHz."""
    v = traj.base_cmd[::hold]
    jerk = jnp.diff(v, 2, axis=0) / (hold * ts) ** 2
    return _rms(jerk, None if weight is None else weight[::hold][1:-1])


def base_share(traj: Trajectory, weight):
    """The base's largest share ``max_k w_k (1 - a_k)`` over the samples, with ``a`` merged
    over the directions it takes over (vx, vy, wz; :func:`jaxcollab.studies.events.merged`).
    At or below ``events.A_ON`` no activation is confirmed during the local work: a bound
    of ``A_ON`` on the local samples is Sec. IV-C's criterion as a constraint with a
    (sub)gradient. Not quite the same: ``a`` that leaves 1 in the local work and passes
    ``1 - A_ON`` only after it makes an activation dated at its onset, inside the local
    work, within the bound."""
    a, _ = event_defs.merged(traj.out.a, traj.out.diag.ramping)
    return jnp.max(weight * (1 - a))


def events(traj: Trajectory, ts):
    """First activation time [s] (the horizon if none), activations and deactivations,
    as ``jaxcollab.studies.events`` defines them (the experiments' events: onsets,
    confirmed by hysteresis, of the merged a on vx, vy, wz); no gradient."""
    act, deact = event_defs.detect(*event_defs.merged(traj.out.a, traj.out.diag.ramping), ts)
    n, dtype = act.shape[0], traj.out.a.dtype
    t_first = jnp.where(jnp.any(act), jnp.argmax(act), n) * ts
    return t_first.astype(dtype), jnp.sum(act).astype(dtype), jnp.sum(deact).astype(dtype)


def evaluate(robot: Robot, traj: Trajectory, ts, local=None, target=None, hold=1) -> Metrics:
    """All metrics of one rollout.

    Args:
        robot: the robot the rollout ran.
        traj: its trajectory (full, or trimmed by :func:`record`).
        ts: sample time [s].
        local: (n,) weights in [0, 1]: 1 where the operator works locally
            (:func:`jaxcollab.sim.scenario_generator.local_work`, the one definition);
            ``None`` counts no sample as local. The other samples are transport: the
            base may carry the tool (``*_transport``).
        target: (n, 3) where the operator wants the TCP (the hand's target, world
            frame) for ``target_gap_rms``. Tracking alone is relative to what the
            controller asks (Eq. 2), so a stiffer damping ``B`` that barely moves scores
            well on it: weight ``target_gap_rms`` whenever ``B`` is tuned.
        hold: samples per base command (the rollout's ``base_period / ts``).

    ``manipulability_min`` and ``distance_min`` read those constraints' diagnostics
    (:data:`NEEDS`): NaN where the config lacks the constraint.
    """
    n = traj.q.shape[0]
    local = jnp.zeros(n, traj.q.dtype) if local is None else local
    transport = 1 - local
    travel, turn = base_travel(traj, ts)
    travel_local, _ = base_travel(traj, ts, local)
    dv, dw = tcp_twist_error(robot, traj)
    acc, jerk, arm_jerk = smoothness(traj, ts)
    t_act, n_act, n_deact = events(traj, ts)
    d = traj.out.diag
    return Metrics(
        base_travel=travel,
        base_turn=turn,
        base_travel_local=travel_local,
        base_share_local=base_share(traj, local),
        base_switches=base_switches(traj),
        tracking_rms=_rms(dv),
        tracking_rms_angular=_rms(dw),
        tracking_transport=_rms(dv, transport[:-1]),
        base_jerk_transport=base_jerk(traj, ts, hold, transport),
        target_gap_rms=jnp.zeros((), traj.q.dtype)
        if target is None
        else _rms(traj.p_tcp_world - target),
        sigma_min=jnp.min(d.sigma_m),
        manipulability_min=_smallest(d, "manipulability_min", (), traj.q.dtype),
        distance_min=_smallest(d, "distance_min", (len(robot.objects),), traj.q.dtype),
        joint_margin=joint_margin(robot, traj.q),
        base_acc_rms=acc,
        base_jerk_rms=jerk,
        arm_jerk_rms=arm_jerk,
        t_activation=t_act,
        n_activations=n_act,
        n_deactivations=n_deact,
        ok=jnp.all(traj.out.ok),
    )


def check_weights(weights: dict) -> dict:
    """Raise ``KeyError`` naming the metrics if ``weights`` names an unknown one."""
    unknown = set(weights) - set(Metrics._fields)
    if unknown:
        raise InvalidStudy(
            f"unknown metric(s) {sorted(unknown)}; expected some of {Metrics._fields}"
        )
    return dict(weights)


def weighted(metrics: Metrics, weights: dict):
    """``sum_name weights[name] * sum(metrics.name)``: a scalar loss (negative weights
    reward margins)."""
    check_weights(weights)
    return sum(w * jnp.sum(getattr(metrics, name)) for name, w in weights.items())
