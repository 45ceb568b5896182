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
from jaxcollab.errors import InvalidConfig, InvalidParams
from jaxcollab.params import ControllerParams, validate
from jaxcollab.redundancy import SHARED
from jaxcollab.robot import load_robot
from jaxcollab.sim import operators
from jaxcollab.studies import events

MODEL = models.path()
NAMES = presets.NAMES
SPLIT = SHARED  # the directions Eq. (6) splits between arm and base (vx, vy, wz)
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


def _mjx(model, robot, dtype):
    m = model if isinstance(model, mujoco.MjModel) else mujoco.MjModel.from_xml_path(str(model))
    return sim.MjxPlant(
        m, load_robot(m) if robot is None else robot, joint_limits=False, dtype=dtype
    )


# The plants a name stands for (the command line's --plant, study files): MJX without
# joint limits, as the paper's experiments run.
PLANTS = {"kinematic": lambda model, robot, dtype: sim.KinematicPlant(), "mjx": _mjx}


def make_plant(plant, model=MODEL, robot=None, dtype=None):
    """``plant`` itself if it is a :class:`sim.Plant` (``sim.KinematicPlant()``,
    ``sim.MjxPlant(...)``, your own); else the plant of :data:`PLANTS` its name stands
    for, on ``model`` (``robot``: its :class:`Robot`, loaded if None) in ``dtype``."""
    if isinstance(plant, str) and plant in PLANTS:
        return PLANTS[plant](model, robot, dtype)
    names = ", ".join(map(repr, PLANTS))
    if isinstance(plant, str):
        raise InvalidConfig(f"unknown plant {plant!r}; the names are {names}")
    if not isinstance(plant, sim.Plant):
        raise InvalidConfig(
            f"plant must be a sim.Plant (an object with init, observe, rates and apply) or a "
            f"name ({names}), got type {type(plant).__name__}"
        )
    return plant


def plant_name(plant):
    """What summaries record for a plant (or a name of :data:`PLANTS`): its ``name``,
    else its class name."""
    return plant if isinstance(plant, str) else getattr(plant, "name", type(plant).__name__)


def setup(
    name,
    *,
    plant="kinematic",
    dtype=None,
    duration=None,
    model=MODEL,
    deactivation_start=None,
    params=None,
    deactivation_confirm=None,
):
    """Robot, parameters, config, rollout function, scenario and start pose of one
    experiment (``presets.get(name)``).

    Args:
        plant: a :class:`sim.Plant` on ``model`` (``sim.KinematicPlant()``,
            ``sim.MjxPlant(...)``) or the name of one in :data:`PLANTS`
            (:func:`make_plant`).
        deactivation_start: Eq. (21)'s rule, ``"real"`` or ``"last"`` (None: the
            preset's, the default ``"real"``).
        deactivation_confirm: Eq. (21)'s confirmation time [s] (None: the default;
            0: the paper's rule).
        params: a :class:`ControllerParams` (None: the preset's; validated, and cast to
            ``dtype`` when given).
        model: a path or an ``MjModel``. The preset's start pose is for the bundled
            robot; another model starts from its keyframe ``home``.
    """
    preset = presets.get(name)  # UnknownExperiment for any other name
    robot = load_robot(model)
    plant = make_plant(plant, model, robot, dtype)
    if params is None:
        params = ControllerParams.paper(name, dtype=dtype)
    else:
        if not isinstance(params, ControllerParams):
            raise InvalidParams(f"params must be a ControllerParams, got {type(params).__name__}")
        params = validate(params)
        if dtype is not None:
            params = jax.tree.map(lambda x: jnp.asarray(x, dtype), params)
    rule = preset.deactivation_start if deactivation_start is None else deactivation_start
    extra = {} if deactivation_confirm is None else {"deactivation_confirm": deactivation_confirm}
    config = ControllerConfig.paper(name, deactivation_start=rule, **extra)
    duration = preset.duration if duration is None else duration
    n = int(round(duration / config.ts))
    p_start, _ = kinematics.tcp_pose_world(
        robot, jnp.asarray(start_pose(name, robot, model)), jnp.zeros(3)
    )
    scenario = operators.from_preset(preset, n, config.ts, np.asarray(p_start))
    rollout = sim.make_rollout(robot, config, plant, base_period=preset.base_period)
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
    deactivation_confirm=None,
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
        deactivation_confirm=deactivation_confirm,
    )
    dtype = jnp.asarray(params.dls.eps).dtype
    q0 = start_pose(name, robot, model)
    traj = jax.block_until_ready(
        rollout(params, scenario, jnp.asarray(q0, dtype), jnp.zeros(3, dtype))
    )
    traj = jax.tree.map(np.asarray, traj)
    t = np.arange(traj.q.shape[0]) * config.ts
    T = float(np.max(params.deactivation.T_deact))
    found = instants(name, traj, t, T, config)
    ev = find_events(traj, config.ts, T)
    return Result(name, params, config, traj, t, ev, found, plant_name(plant))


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


def find_events(traj, ts, T_deact, constraint=None):
    """The events of ``events.detect`` on ``traj`` (the merged ``a``, or one constraint's
    ``a_each`` with ``constraint``): ``activations`` and ``deactivations`` [s] at their
    onsets; ``t_activation`` is the first activation, ``t_deactivation_start``/``_end``
    the first deactivation after it and ``T_deact`` later."""
    a = traj.out.a if constraint is None else traj.out.diag.a_each
    act, deact = events.detect(*events.merged(a, traj.out.diag.ramping, constraint), ts)
    acts, deacts = events.times(act, ts), events.times(deact, ts)
    start = _first(deacts, acts[0] if acts else None)
    return {
        "t_activation": _first(acts),
        "t_deactivation_start": start,
        "t_deactivation_end": None if start is None else start + T_deact,
        "activations": acts,
        "deactivations": deacts,
    }


def _first(xs, after=None):
    xs = [x for x in xs if after is None or x >= after]
    return xs[0] if xs else None


def instants(name, traj, t, T_deact, config):
    """The instants the paper reports for ``name`` (keys of its ``paper_instants``),
    measured on ``traj`` [s] from its events; None where the event does not happen."""
    ts = config.ts
    ev = find_events(traj, ts, T_deact)
    if name == "singularity":
        return {k: ev[k] for k in ("t_activation", "t_deactivation_start")}
    if name == "manipulability":  # the arm stops (a < A_STOP); Eq. (21) frees it again
        stopped = np.flatnonzero(traj.out.a[:, 0] < A_STOP)
        at = float(t[stopped[0]]) if stopped.size else None
        return {"t_arm_moves_again": None if at is None else _first(ev["deactivations"], at)}
    if name == "operator":
        start = ev["t_activation"]
        own = find_events(traj, ts, T_deact, config.names.index("distance"))
        push = _first(own["activations"], start)
        return {
            "t_local_work_end": start,
            "t_deactivation": ev["t_deactivation_start"],
            "t_workspace_constraint": push,
            "t_workspace_release": _first(own["deactivations"], push),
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
            "deactivation_confirm_s": r.config.deactivation_confirm,
            "a_max_jump": a_max_jump(r),
            "constraints": list(r.config.names),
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
        a_each=d.a_each,
        ramping=d.ramping,
    )
    for c in r.config.constraints:  # "NAME/KEY": each constraint's diagnostics and series
        m = d.measures[c.name]
        series |= {f"{c.name}/{k}": v for k, v in (dict(m) | c.series(m)).items()}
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
