"""Interactive comanipulation: MuJoCo's viewer on the simulated robot, the controller at
1 kHz, the mouse's perturbation force on the tool as the operator's wrench h_ext."""

import os
import sys
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxcollab import controller, kinematics, mjcf, presets, sim
from jaxcollab.config import ControllerConfig
from jaxcollab.errors import NoDisplay
from jaxcollab.params import ControllerParams
from jaxcollab.robot import load_robot
from jaxcollab.tools.video import A_AXES
from jaxcollab.types import ControllerInputs

# A mouse drag pulls like the simulated hand of Sec. IV-C (presets.HAND_GAINS).
HAND_STIFFNESS = presets.HAND_GAINS["stiffness"]  # [N/m]
HAND_ROT_STIFFNESS = presets.HAND_GAINS["rot_stiffness"]  # [N m/rad]
FRAME_RATE = 60.0  # [Hz] redraws; the control steps that fall due between two run together
MAX_STEPS_PER_FRAME = 2000  # beyond this the simulation falls behind real time (reported)


class Readout(NamedTuple):
    """What one control step reports (host NumPy values)."""

    a: np.ndarray  # (6,) merged a values, Eq. (22)
    active: tuple[str, ...]  # constraints below 1 on a split direction (vx, vy, wz)
    ramping: tuple[str, ...]  # constraints whose Eq. (21) ramp runs
    h_ext: np.ndarray  # (6,) operator wrench at the TCP, tool frame [N, N m]
    xdot_base: np.ndarray  # (3,) base twist (vx, vy, wz) in B


class ControlPath:
    """The controller on a MuJoCo C simulation: ``path(data)`` reads the joints and
    the perturbation forces in ``data.xfrc_applied``, runs one jitted controller
    step and writes ``data.ctrl``; call it before each ``mj_step``.

    Forces on the TCP's body and the bodies below it (the tool) become ``h_ext``:
    moved from each body's centre of mass to the TCP and expressed in the tool frame,
    the inverse of how :class:`jaxcollab.sim.MjxPlant` applies a TCP wrench. They
    also act on the simulation itself, as the operator's hand does.

    Args:
        model: the MJCF model (``MjModel``), with a velocity actuator on every arm
            and base joint (as ``models/*.xml`` and ``mounting.mount`` have).
        params: controller parameters (default: the paper's Sec. IV-C values).
        config: controller structure (default: all four constraints).
        data: the data whose TCP orientation is the reference of Eq. (17) (default:
            keyframe ``home``).
    """

    def __init__(self, model, params=None, config=None, data=None):
        self.robot = robot = load_robot(model)
        self.params = params = params or ControllerParams.paper("operator")
        self.config = config = config or ControllerConfig.paper("operator")
        m = model
        self.at = at = mjcf.bind(m, robot, "the viewer")
        below = lambda b: b == at.tcp_body or (b > 0 and below(m.body_parentid[b]))
        self.tool_bodies = np.array([b for b in range(m.nbody) if below(b)])
        if data is None:
            data = at.reset(m, mujoco.MjData(m))
        dtype = jnp.result_type(float)
        self._dtype = np.dtype(dtype)
        self.state = controller.init(
            robot, params, jnp.asarray(data.qpos[at.arm_qpos], dtype), config
        )
        nj, k = robot.nj, len(config.constraints)
        self._slices = np.cumsum([nj, 3, 6, k, k, 6, 3])[:-1]
        split = list(A_AXES.values())

        @jax.jit
        def tick(state, x):
            # x = [q (nj), q_base (3), f (3), torque about the world origin (3)], world frame
            q, q_base, f, tau0 = x[:nj], x[nj : nj + 3], x[nj + 3 : nj + 6], x[nj + 6 :]
            p, R = kinematics.tcp_pose_world(robot, q, q_base)
            tau = tau0 - jnp.cross(p, f)  # the same wrench, about the TCP
            h_tool = jnp.concatenate([R.T @ f, R.T @ tau])
            zero = jnp.zeros(6, x.dtype)
            inputs = ControllerInputs(q, h_tool, zero, zero, q_base)
            state, out = controller.step(robot, params, state, inputs, config)
            d = out.diag
            y = [
                out.qdot,
                sim.base_twist_world(q_base, out.xdot_base),
                out.a,
                d.a_each[:, split].min(axis=1),
                d.ramping[:, split].any(axis=1).astype(x.dtype),
                h_tool,
                out.xdot_base,
            ]
            return state, jnp.concatenate(y)

        self._tick = tick

    def __call__(self, d: mujoco.MjData) -> Readout:
        f = d.xfrc_applied[self.tool_bodies]
        tau0 = f[:, 3:] + np.cross(d.xipos[self.tool_bodies], f[:, :3])
        x = np.concatenate(
            [d.qpos[self.at.arm_qpos], d.qpos[self.at.base_qpos], f[:, :3].sum(0), tau0.sum(0)]
        )
        self.state, y = self._tick(self.state, x.astype(self._dtype))
        qdot, ctrl_base, a, a_min, ramp, h, xb = np.split(np.asarray(y, float), self._slices)
        d.ctrl[self.at.arm_act] = qdot
        d.ctrl[self.at.base_act] = ctrl_base
        names = self.config.names
        return Readout(
            a=a,
            active=tuple(c for c, v in zip(names, a_min) if v < 1),
            ramping=tuple(c for c, r in zip(names, ramp) if r),
            h_ext=h,
            xdot_base=xb,
        )


def step(m, d, path: ControlPath, perturb: mujoco.MjvPerturb) -> Readout:
    """One 1 kHz sample: the perturbation's force into ``d.xfrc_applied``, the
    controller (``path``), then ``mj_step``."""
    d.xfrc_applied[:] = 0
    # MuJoCo's drag spring is stiffness x the selection's local mass: make it the
    # simulated hand's stiffness (operators.HAND).
    mass = max(perturb.localmass, 1e-6)
    m.vis.map.stiffness = HAND_STIFFNESS / mass
    m.vis.map.stiffnessrot = HAND_ROT_STIFFNESS / mass
    mujoco.mjv_applyPerturbForce(m, d, perturb)
    readout = path(d)
    mujoco.mj_step(m, d)
    return readout


class Session(NamedTuple):
    """What :func:`run` did."""

    data: mujoco.MjData  # the final state
    steps: int  # control steps (one mj_step each)
    frames: int  # redraws
    wall_s: float  # [s] from the first step to the last
    real_time_factor: float  # simulated time / wall time (1: real time)


def overlay_text(r: Readout, rate, real_time_factor=None):
    """Left and right columns of the viewer's text overlay (``rate``: control steps per
    wall-clock second)."""
    left = [*A_AXES, "active", "releasing", "|f|, |tau|", "base (vx, vy, wz)", "rate"]
    right = [f"{r.a[k]:.3f}" for k in A_AXES.values()] + [
        ", ".join(r.active) or "none (arm only)",
        ", ".join(r.ramping) or "-",
        f"{np.linalg.norm(r.h_ext[:3]):.1f} N, {np.linalg.norm(r.h_ext[3:]):.2f} N m",
        "{:+.2f} {:+.2f} {:+.2f}".format(*r.xdot_base),
        f"{rate:.0f} Hz",
    ]
    if real_time_factor is not None:
        left.append("real time")
        right.append(f"{real_time_factor:.2f} x")
    return "\n".join(left), "\n".join(right)


def check_display():
    """Raise :class:`NoDisplay` where no screen is available."""
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        raise NoDisplay(
            "no display (DISPLAY and WAYLAND_DISPLAY are unset): the viewer needs a screen; "
            "headless, render a video instead: jaxcollab experiment operator --video"
        )


def run(model, *, duration=None, params=None, config=None):
    """Open the passive viewer and run the controller at 1 kHz of simulated time, in
    real time, until it is closed (or ``duration`` [s] of simulated time).

    Like MuJoCo's ``simulate``, each redraw (``FRAME_RATE``) runs every control step
    that has fallen due since the last one under a single hold of the viewer's lock,
    so the rendering's speed does not slow the simulation; the overlay reports the
    step rate and the real-time factor. Drag the tool with Ctrl + right mouse button
    (translate) or Ctrl + left (rotate): the perturbation spring pulls with
    ``HAND_STIFFNESS`` [N/m] per metre of drag (``HAND_ROT_STIFFNESS`` for rotations).

    Args:
        params: a :class:`ControllerParams` (None: the operator preset's).
        config: a :class:`ControllerConfig` (None: the operator preset's).

    Returns:
        a :class:`Session` (final ``MjData``, steps, frames, real-time factor).

    Raises:
        NoDisplay: where there is no screen or GLFW cannot open a window.
    """
    import mujoco.viewer

    check_display()
    m = model if isinstance(model, mujoco.MjModel) else mujoco.MjModel.from_xml_path(str(model))
    path = ControlPath(m, params, config)
    d = path.at.reset(m, mujoco.MjData(m))
    path(d)  # compile before the clock starts
    mujoco.mj_forward(m, d)
    try:
        handle = mujoco.viewer.launch_passive(m, d)
    except Exception as e:  # GLFW without a usable screen
        raise NoDisplay(f"MuJoCo's viewer could not open a window: {e}") from e
    ts = m.opt.timestep
    total = None if duration is None else int(round(duration / ts))
    n = frames = 0
    with handle as v:
        with v.lock():
            mujoco.mjv_defaultFreeCamera(m, v.cam)  # the model's default view of the robot
        start = last = time.perf_counter()
        while v.is_running() and (total is None or n < total):
            now = time.perf_counter()
            due = int((now - start) / ts) - n  # steps of simulated time owed to the clock
            if total is not None:
                due = min(due, total - n)
            if due > MAX_STEPS_PER_FRAME:  # slower than real time: fall behind, say so
                start += (due - MAX_STEPS_PER_FRAME) * ts
                due = MAX_STEPS_PER_FRAME
            readout = None
            with v.lock():  # one hold per frame, for every step due
                for _ in range(max(due, 0)):
                    readout = step(m, d, path, v.perturb)
            n += max(due, 0)
            if readout is not None:  # set_texts takes the lock itself
                wall = max(time.perf_counter() - last, 1e-9)
                v.set_texts(
                    (
                        None,
                        mujoco.mjtGridPos.mjGRID_TOPLEFT,
                        *overlay_text(readout, n / wall, d.time / wall),
                    )
                )
            v.sync()
            frames += 1
            wait = last + frames / FRAME_RATE - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
        wall = time.perf_counter() - last
    return Session(d, n, frames, wall, d.time / max(wall, 1e-9))
