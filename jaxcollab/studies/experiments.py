"""The paper's experiments (Sec. IV-A1..4 and IV-C) on the bundled robot: run them
(``jaxcollab.presets`` holds each one's values and scenario), find their events and
instants, save the time series, a summary and the figure (``figures``)."""

import json
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxcollab import kinematics, models, presets, sim
from jaxcollab.config import ControllerConfig
from jaxcollab.errors import InvalidParams
from jaxcollab.params import ControllerParams, validate
from jaxcollab.robot import load_robot
from jaxcollab.sim import operators

MODEL = models.path()
NAMES = presets.NAMES
SPLIT = (0, 1, 5)  # the directions Eq. (6) splits between arm and base (vx, vy, wz)
# Event detection (hysteresis): a constraint is active once a < 1 - A_ON, free again
# once a >= 1 - A_OFF; the event is dated where a first left 1 - A_OFF. Round-off
# flicker (float32: ~1e-7) never crosses A_ON, so it never makes an event.
A_ON, A_OFF = 1e-3, 1e-5
JUMP = 0.02  # a larger change of a in one 1 ms sample is a jump, not a smooth transfer
A_STOP = 0.05  # IV-A2's arm "at rest": the base takes over 95% of the reference


class Result(NamedTuple):
    name: str
    params: ControllerParams
    config: ControllerConfig
    traj: sim.Trajectory
    t: np.ndarray
    events: dict
    instants: dict
    plant: str = "kinematic"


def _plant(plant, model, robot, dtype):
    if plant == "kinematic":
        return sim.KinematicPlant()
    if plant == "mjx":
        m = model if isinstance(model, mujoco.MjModel) else mujoco.MjModel.from_xml_path(str(model))
        return sim.MjxPlant(m, robot, joint_limits=False, dtype=dtype)
    raise ValueError(f"plant must be 'kinematic' or 'mjx', got {plant!r}")


def setup(
    name,
    *,
    plant="kinematic",
    dtype=None,
    duration=None,
    model=MODEL,
    deactivation_start=None,
    params=None,
):
    """Robot, parameters, config, rollout function, scenario and start pose of one
    experiment (``presets.get(name)``).

    Args:
        deactivation_start: Eq. (21)'s rule, ``"real"`` or ``"last"`` (None: the
            preset's, the default ``"real"``).
        params: a :class:`ControllerParams` (None: the preset's; validated, and cast to
            ``dtype`` when given).
        model: a path or an ``MjModel``. The preset's start pose is for the bundled
            robot; another model starts from its keyframe ``home``.
    """
    preset = presets.get(name)  # UnknownExperiment for any other name
    robot = load_robot(model)
    if params is None:
        params = ControllerParams.paper(name, dtype=dtype)
    else:
        if not isinstance(params, ControllerParams):
            raise InvalidParams(f"params must be a ControllerParams, got {type(params).__name__}")
        params = validate(params)
        if dtype is not None:
            params = jax.tree.map(lambda x: jnp.asarray(x, dtype), params)
    rule = preset.deactivation_start if deactivation_start is None else deactivation_start
    config = ControllerConfig.paper(name, deactivation_start=rule)
    duration = preset.duration if duration is None else duration
    n = int(round(duration / config.ts))
    p_start, _ = kinematics.tcp_pose_world(
        robot, jnp.asarray(start_pose(name, robot, model)), jnp.zeros(3)
    )
    scenario = operators.from_preset(preset, n, config.ts, np.asarray(p_start))
    rollout = sim.make_rollout(
        robot, config, _plant(plant, model, robot, dtype), base_period=preset.base_period
    )
    return robot, params, config, rollout, scenario


def start_pose(name, robot, model=MODEL):
    """The arm's start pose (nj,): the preset's on the bundled robot, else ``home``."""
    q0 = presets.get(name).q0
    bundled = not isinstance(model, mujoco.MjModel) and Path(model).resolve() == MODEL.resolve()
    if q0 is not None and len(q0) == robot.nj and bundled:
        return np.asarray(q0)
    return np.asarray(robot.q_home)


def run(
    name,
    *,
    plant="kinematic",
    dtype=None,
    duration=None,
    deactivation_start=None,
    model=MODEL,
    params=None,
):
    """Run one experiment; returns its trajectory, events and instants (arguments as
    :func:`setup`)."""
    robot, params, config, rollout, scenario = setup(
        name,
        plant=plant,
        dtype=dtype,
        duration=duration,
        deactivation_start=deactivation_start,
        model=model,
        params=params,
    )
    dtype = jnp.asarray(params.dls.eps).dtype
    q0 = start_pose(name, robot, model)
    traj = jax.block_until_ready(
        rollout(params, scenario, jnp.asarray(q0, dtype), jnp.zeros(3, dtype))
    )
    traj = jax.tree.map(np.asarray, traj)
    t = np.arange(traj.q.shape[0]) * config.ts
    T = float(np.max(params.deactivation.T_deact))
    preset = presets.get(name)
    events = find_events(traj, t, T, preset.direction, config.ts)
    found = instants(name, traj, t, T, config)
    return Result(name, params, config, traj, t, events, found, plant)


def extension_for(result: Result, **kwargs):
    """The same experiment under the other deactivation rule where that is the
    extension ``"last"`` and it is better (the default ``"real"`` makes ``a`` jump when a
    ramp ends inside the band: docs/experiments.md); else None. ``kwargs`` as :func:`run`
    (without ``deactivation_start``)."""
    if result.config.deactivation_start != "real":
        return None
    other = run(result.name, deactivation_start="last", **kwargs)
    better = a_max_jump(result) > JUMP and a_max_jump(other) < a_max_jump(result) / 2
    return other if better else None


def activations(a, t):
    """Times [s] at which ``a`` (n,) leaves 1, with hysteresis: it must fall below
    ``1 - A_ON`` after having been at ``1 - A_OFF`` or above. Each is dated at the
    first sample below 1 of the run that crossed (where the base starts to move)."""
    out, free, one, since = [], bool(a[0] >= 1 - A_OFF), -1, 0
    if not free:
        out.append(float(t[0]))
    for i in np.flatnonzero((a >= 1 - A_OFF) | (a < 1 - A_ON)):
        if a[i] >= 1 - A_OFF:
            if not free:
                free, since = True, i
            if a[i] >= 1:
                one = i
        elif free:
            out.append(float(t[max(one, since - 1) + 1]))
            free = False
    return out


def full_ramps(ramping, t, T_deact, ts):
    """Start times [s] of the Eq. (21) ramps in ``ramping`` (n,) that ran their whole
    ``T_deact`` (cancelled ones do not count)."""
    edges = np.flatnonzero(np.diff(np.r_[0, ramping.astype(int), 0]))
    runs = edges.reshape(-1, 2)  # [start, stop) of each run of ramping samples
    return [float(t[s]) for s, e in runs if (e - s) * ts >= T_deact - 1.5 * ts]


def find_events(traj, t, T_deact, direction, ts):
    """Events on the figure's direction: ``activations`` (``a`` leaves 1, with
    hysteresis), ``deactivations`` (complete Eq. (21) ramps); ``t_activation`` is the
    first activation, ``t_deactivation_start``/``_end`` the first complete ramp after it.
    """
    acts = activations(traj.out.a[:, direction], t)
    full = full_ramps(traj.out.diag.ramping[:, :, direction].any(axis=1), t, T_deact, ts)
    ev = {
        "t_activation": acts[0] if acts else None,
        "t_deactivation_start": None,
        "t_deactivation_end": None,
        "activations": acts,
        "deactivations": full,
    }
    after = [x for x in full if acts and x >= acts[0]]
    if after:
        ev["t_deactivation_start"] = after[0]
        ev["t_deactivation_end"] = after[0] + T_deact
    return ev


def _first(xs, after=None):
    xs = [x for x in xs if after is None or x >= after]
    return xs[0] if xs else None


def instants(name, traj, t, T_deact, config):
    """The instants the paper reports for ``name`` (keys of its ``paper_instants``),
    measured on ``traj`` [s]; None where the event does not happen."""
    d, ts = traj.out.diag, config.ts
    if name == "singularity":
        ev = find_events(traj, t, T_deact, 0, ts)
        return {k: ev[k] for k in ("t_activation", "t_deactivation_start")}
    if name == "manipulability":  # the arm stops (a < A_STOP); Eq. (21) frees it again
        a = traj.out.a[:, 0]
        stopped = np.flatnonzero(a < A_STOP)
        ramps = full_ramps(d.ramping[:, :, 0].any(axis=1), t, T_deact, ts)
        at = float(t[stopped[0]]) if stopped.size else None
        return {"t_arm_moves_again": None if at is None else _first(ramps, at)}
    if name == "operator":
        a = traj.out.a[:, SPLIT].min(axis=1)
        k = config.constraints.index("distance")
        start = _first(activations(a, t))
        ramps = full_ramps(d.ramping[:, :, SPLIT].any(axis=(1, 2)), t, T_deact, ts)
        n = int(round(T_deact / ts))  # the ramp that gives the arm back (a nears 1)
        ramps = [x for x in ramps if a[int(round(x / ts)) :][:n].max() >= 0.9]
        push = _first(activations(d.a_each[:, k, SPLIT].min(axis=1), t), start)
        free = full_ramps(d.ramping[:, k, SPLIT].any(axis=1), t, T_deact, ts)
        return {
            "t_local_work_end": start,
            "t_deactivation": _first(ramps, start),
            "t_workspace_constraint": push,
            "t_workspace_release": _first(free, push),
        }
    return {}


def a_max_jump(result):
    """The largest change of the merged ``a`` over one sample, on the split directions."""
    return float(np.abs(np.diff(result.traj.out.a[:, SPLIT], axis=0)).max())


def _rounded(x):
    """Times and values for JSON: floats to 1 us / 1e-6, recursively."""
    if isinstance(x, float):
        return round(x, 6)
    if isinstance(x, dict):
        return {k: _rounded(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_rounded(v) for v in x]
    return x


def summary(result: Result):
    """What ``NAME.json`` holds."""
    r, preset = result, presets.get(result.name)
    flat = {k: float(np.max(v)) for k, v in r.params.flat().items() if np.ndim(v) == 0}
    return _rounded(
        {
            **r.events,
            "paper_instants": dict(preset.paper_instants),
            "instants": r.instants,
            "plant": r.plant,
            "deactivation_start": r.config.deactivation_start,
            "a_max_jump": a_max_jump(r),
            "constraints": list(r.config.constraints),
            "parameters": flat,
            "base_period_s": preset.base_period,
            "duration_s": float(r.t[-1] + r.config.ts),
        }
    )


def save(result: Result, out_dir, extension: Result | None = None):
    """Write ``NAME.png`` (the figure; with ``extension``, the same run under the other
    deactivation rule beside it), ``NAME.npz`` and ``NAME.json``; returns the summary."""
    from jaxcollab.studies import figures

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    r, tr, d = result, result.traj, result.traj.out.diag
    series = dict(
        t=r.t,
        q=tr.q,
        base_pose=tr.q_base,
        xdot=d.xdot,
        xdot_arm=d.xdot_arm,
        xdot_base=tr.base_cmd,
        a=tr.out.a,
        qdot=tr.out.qdot,
        h_ext=tr.h_ext,
        p_tcp_world=tr.p_tcp_world,
        sigma_m=d.sigma_m,
        lambda2=d.lambda2,
        m=d.m,
        distance=d.distance,
        dtheta=d.dtheta,
        a_each=d.a_each,
        ramping=d.ramping,
        dx=figures.distance_x(d),
    )
    np.savez_compressed(out_dir / f"{r.name}.npz", **series)
    figures.plot(r, out_dir / f"{r.name}.png", extension)
    out = summary(r)
    if extension is not None:
        out["extension"] = {
            k: summary(extension)[k]
            for k in (
                "deactivation_start",
                "instants",
                "a_max_jump",
                "activations",
                "deactivations",
            )
        }
    (out_dir / f"{r.name}.json").write_text(json.dumps(out, indent=2) + "\n")
    return out
