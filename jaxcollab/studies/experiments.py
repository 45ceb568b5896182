"""The paper's experiments (Sec. IV-A1..4 and IV-C) on the bundled robot: run, find
the events, plot the paper's three panels, save the time series."""

import json
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxcollab import kinematics, models, sim
from jaxcollab.config import ControllerConfig
from jaxcollab.params import ControllerParams
from jaxcollab.robot import load_robot
from jaxcollab.sim import operators

MODEL = models.path()
NAMES = ("singularity", "manipulability", "distance", "angular", "operator")
SPEED, YAW_RATE = 0.05, 0.15  # Sec. IV-A reference magnitudes [m/s, rad/s] (ours)
T_REVERSE = 9.5  # [s] the Sec. IV-A reference reverses here (the paper's Fig. 2: ~9.75 s)

# What each experiment drives, which direction its figure shows, and what the paper
# reports (Sec. IV-A, IV-C) for comparison.
SPECS = {
    "singularity": dict(
        axis=0,
        speed=SPEED,
        duration=18.0,
        direction=0,
        paper={"t_activation": 6.65, "t_deactivation_start": 9.75},
    ),
    "manipulability": dict(
        axis=0, speed=SPEED, duration=18.0, direction=0, paper={"t_arm_moves_again": 10.0}
    ),
    "distance": dict(axis=0, speed=-SPEED, duration=18.0, direction=0, paper={}),
    "angular": dict(axis=5, speed=YAW_RATE, duration=18.0, direction=5, paper={}),
    "operator": dict(
        duration=45.0,
        direction=0,
        paper={
            "t_local_work_end": 12.0,
            "t_deactivation": 30.0,
            "t_workspace_constraint": 38.0,
            "t_workspace_release": 47.0,
        },
    ),
}


class Result(NamedTuple):
    name: str
    params: ControllerParams
    config: ControllerConfig
    traj: sim.Trajectory
    t: np.ndarray
    events: dict


def setup(
    name, *, plant="kinematic", dtype=None, duration=None, model=MODEL, deactivation_start="last"
):
    """Robot, parameters, config, rollout function and scenario of one experiment.

    ``deactivation_start="last"`` (our default here) starts a ramp of Eq. (21) from the
    value last commanded; the default ``"real"`` (a_r) makes ``a`` drop back to ``a_r`` when a
    ramp ends before the arm has left the constraint's band (README).
    """
    if name not in SPECS:
        raise ValueError(f"unknown experiment {name!r}; expected one of {NAMES}")
    spec = SPECS[name]
    robot = load_robot(model)
    params = ControllerParams.paper(name, dtype=dtype)
    config = ControllerConfig.paper(name, deactivation_start=deactivation_start)
    if plant == "kinematic":
        p = sim.KinematicPlant()
    elif plant == "mjx":
        m = model if isinstance(model, mujoco.MjModel) else mujoco.MjModel.from_xml_path(str(model))
        p = sim.MjxPlant(m, robot, joint_limits=False, dtype=dtype)
    else:
        raise ValueError(f"plant must be 'kinematic' or 'mjx', got {plant!r}")
    duration = spec["duration"] if duration is None else duration
    n = int(round(duration / config.ts))
    if name == "operator":
        p_start, _ = kinematics.tcp_pose_world(robot, robot.q_home, jnp.zeros(3))
        scenario = operators.hand_scenario(n, config.ts, np.asarray(p_start))
    else:
        scenario = operators.twist_profile(
            n, config.ts, axis=spec["axis"], speed=spec["speed"], t_reverse=T_REVERSE
        )
    rollout = sim.make_rollout(robot, config, p)
    return robot, params, config, rollout, scenario


def run(
    name, *, plant="kinematic", dtype=None, duration=None, deactivation_start="last", model=MODEL
):
    """Run one experiment (on ``model``: a path or an ``MjModel``); returns its
    trajectory and events."""
    robot, params, config, rollout, scenario = setup(
        name,
        plant=plant,
        dtype=dtype,
        duration=duration,
        deactivation_start=deactivation_start,
        model=model,
    )
    dtype = jnp.asarray(params.dls.eps).dtype
    traj = jax.block_until_ready(
        rollout(params, scenario, jnp.asarray(robot.q_home, dtype), jnp.zeros(3, dtype))
    )
    traj = jax.tree.map(np.asarray, traj)
    t = np.arange(traj.q.shape[0]) * config.ts
    events = find_events(
        traj, t, float(params.deactivation.T_deact), SPECS[name]["direction"], config.ts
    )
    return Result(name, params, config, traj, t, events)


def find_events(traj, t, T_deact, direction, ts):
    """Events on the figure's direction.

    Activations: ``a`` leaves 1. Deactivations: ramps of Eq. (21) that run their full
    ``T_deact`` (cancelled ones do not count). ``t_activation`` is the first
    activation, ``t_deactivation_start``/``_end`` the first complete ramp after it.
    """
    a = traj.out.a[:, direction]
    ramping = traj.out.diag.ramping[:, :, direction].any(axis=1)
    leaves = np.flatnonzero((a[1:] < 1) & (a[:-1] == 1)) + 1
    activations = [float(t[i]) for i in ([0] if a[0] < 1 else []) + list(leaves)]
    edges = np.flatnonzero(np.diff(np.r_[0, ramping.astype(int), 0]))
    runs = edges.reshape(-1, 2)  # [start, stop) of each run of ramping samples
    full = [float(t[s]) for s, e in runs if (e - s) * ts >= T_deact - 1.5 * ts]
    ev = {
        "t_activation": activations[0] if activations else None,
        "t_deactivation_start": None,
        "t_deactivation_end": None,
        "activations": activations,
        "deactivations": full,
    }
    after = [x for x in full if ev["t_activation"] is not None and x >= ev["t_activation"]]
    if after:
        ev["t_deactivation_start"] = after[0]
        ev["t_deactivation_end"] = after[0] + T_deact
    return ev


MEASURES = {  # experiment -> (npz key, label, diag -> value, threshold names)
    "singularity": ("sigma_m", "smallest singular value σm", lambda d: d.sigma_m, ("eps",)),
    "manipulability": ("m", "manipulability m", lambda d: d.m, ("m_th", "m_min")),
    "distance": (
        "dx",
        "distance |Δp_x| to the base body [m]",
        lambda d: np.abs(d.p_obj[:, 0, 0] - d.p_sphere[:, 0, 0]),
        ("d_th", "d_min"),
    ),
    "angular": (
        "dtheta_z",
        "angular deviation Δθz [rad]",
        lambda d: d.dtheta[:, 2],
        ("dtheta_th", "dtheta_max"),
    ),
}


def save(result: Result, out_dir):
    """Write ``NAME.png`` (the paper's three panels), ``NAME.npz`` and ``NAME.json``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    r, tr, d = result, result.traj, result.traj.out.diag
    spec = SPECS[r.name]
    flat = {k: float(np.max(v)) for k, v in r.params.flat().items() if np.ndim(v) == 0}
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
    )
    names = list(MEASURES) if r.name == "operator" else [r.name]
    for n in names:
        series[MEASURES[n][0]] = MEASURES[n][2](d)
    np.savez_compressed(out_dir / f"{r.name}.npz", **series)

    fig, ax = plt.subplots(3, 1, sharex=True, figsize=(8, 8))
    for i, n in enumerate(names):
        key, label, _, ths = MEASURES[n]
        ax[0].plot(r.t, series[key], color=f"C{i}", label=label)
        for j, th in enumerate(ths):
            ax[0].axhline(flat[th], color=f"C{i}", ls=("--", ":")[j], lw=0.8, label=th)
    ax[0].legend(loc="upper right", fontsize=7)
    labels = {0: "a_vx", 1: "a_vy", 5: "a_wz"}
    for i, lab in labels.items():
        ax[1].plot(r.t, tr.out.a[:, i], label=lab, lw=1.5 if i == spec["direction"] else 1)
    ev = r.events
    for key, style in (
        ("t_activation", "k--"),
        ("t_deactivation_start", "g--"),
        ("t_deactivation_end", "r--"),
    ):
        if ev[key] is not None:
            ax[1].axvline(ev[key], color=style[0], ls="--", lw=0.8, label=key[2:])
    ax[1].set_ylim(-0.05, 1.05)
    ax[1].set_ylabel("constraints a")
    ax[1].legend(loc="lower left", fontsize=7)
    i = spec["direction"]
    unit = "rad/s" if i == 5 else "m/s"
    comp = "ωz" if i == 5 else "vx"
    ax[2].plot(r.t, d.xdot[:, i], label=comp)
    ax[2].plot(r.t, d.xdot_arm[:, i], label=f"{comp} arm")
    ax[2].plot(r.t, tr.base_cmd[:, 2 if i == 5 else 0], label=f"{comp} base")
    ax[2].set_ylabel(f"velocity [{unit}]")
    ax[2].set_xlabel("time [s]")
    ax[2].legend(loc="lower left", fontsize=7)
    fig.suptitle(f"{r.name}: constraints {', '.join(r.config.constraints)}")
    fig.tight_layout()
    fig.savefig(out_dir / f"{r.name}.png", dpi=90)
    plt.close(fig)

    summary = {
        **ev,
        "paper": spec["paper"],
        "constraints": list(r.config.constraints),
        "parameters": flat,
        "duration_s": float(r.t[-1] + r.config.ts),
    }
    (out_dir / f"{r.name}.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
