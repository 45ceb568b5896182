"""Interactive comanipulation (viewer.py), headless: a scripted mouse perturbation on
the tool drives the controller on MuJoCo C at 1 kHz."""

import mujoco
import numpy as np
import pytest

from jaxcollab.studies import experiments
from jaxcollab.tools import viewer

from helpers import DTYPE


@pytest.fixture(scope="module")
def control_path():
    m = mujoco.MjModel.from_xml_path(str(experiments.MODEL))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    return m, d, viewer.ControlPath(m, data=d)


def drag(m, d, body):
    """What the viewer's Ctrl + right drag sets: a translation perturbation of ``body``."""
    pert = mujoco.MjvPerturb()
    mujoco.mjv_defaultPerturb(pert)
    pert.select, pert.active = body, int(mujoco.mjtPertBit.mjPERT_TRANSLATE)
    pert.localmass = 2.0  # set by the viewer on a click; the force must not depend on it
    mujoco.mj_kinematics(m, d)
    pert.localpos[:] = 0
    return pert, d.xpos[body].copy()


def test_tool_force_becomes_h_ext_in_the_tool_frame(control_path):
    """The perturbation's force and torque at the tool body's centre of mass, moved to
    the TCP and expressed in the tool frame, do the same generalized work."""
    m, _, path = control_path
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    body = path.tool_bodies[0]
    wrench = np.array([3.0, -2.0, 5.0, 0.4, -0.2, 0.3])
    d.xfrc_applied[body] = wrench
    h = path(d).h_ext
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tcp")
    R = d.site_xmat[site].reshape(3, 3)
    f, tau = R @ h[:3], R @ h[3:]
    jc, jt = [np.zeros((3, m.nv)), np.zeros((3, m.nv))], [np.zeros((3, m.nv)), np.zeros((3, m.nv))]
    mujoco.mj_jac(m, d, *jc, d.xipos[body], body)
    mujoco.mj_jac(m, d, *jt, d.site_xpos[site], body)
    want = jc[0].T @ wrench[:3] + jc[1].T @ wrench[3:]
    np.testing.assert_allclose(jt[0].T @ f + jt[1].T @ tau, want, rtol=1e-5, atol=1e-5)
    assert path.state.step.dtype == np.int32 and path._dtype == DTYPE


def test_scripted_drag_moves_the_base_only_at_a_constraint(control_path):
    m, d, path = control_path
    body = path.tool_bodies[0]
    pert, p0 = drag(m, d, body)
    log = []
    R_tool = d.site_xmat[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tcp")].reshape(3, 3)
    for i in range(5000):  # 5 s at 1 kHz: drag the tool 1.2 m forward over 3 s
        pert.refselpos[:] = p0 + np.array([1.2, 0.0, 0.0]) * min(1.0, i / 3000)
        r = viewer.step(m, d, path, pert)
        f_world = R_tool @ r.h_ext[:3]  # R_tool: a view, updated by mj_step
        log.append((d.time, np.abs(r.xdot_base).max(), r.a[0], r.active, f_world))
    t, base, a, active, f = (np.array(x, dtype=object) for x in zip(*log))
    moving = np.flatnonzero(base.astype(float) > 1e-9)
    assert moving.size, "the base takes over"
    t0 = t[moving[0]]
    assert t0 > 0.3, "the base stays still while the arm can follow"
    assert np.all(a[: moving[0]].astype(float) > 0.999) and active[moving[0]], (
        "until a constraint activates"
    )
    f = np.array(list(f), float)
    assert f[100:3000, 0].min() > 3, "h_ext (tool frame) is the drag forward"
    assert d.qpos[0] > 0.5, "the base carried the arm forward"
    tcp = d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tcp")]
    assert tcp[0] > 1.9, "the tool followed the drag"


def test_overlay_text_names_the_active_constraint():
    r = viewer.Readout(np.r_[0.5, 1, 1, 1, 1, 0.25], ("singularity",), (), np.ones(6), np.zeros(3))
    left, right = viewer.overlay_text(r, 1000.0)
    assert left.splitlines()[:4] == ["a_vx", "a_vy", "a_wz", "active"]
    assert right.splitlines()[:4] == ["0.500", "1.000", "0.250", "singularity"]


def test_no_display_is_said_clearly(monkeypatch, capsys):
    from jaxcollab import cli

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(viewer.sys, "platform", "linux")
    assert cli.main(["viewer"]) == 2
    assert "no display (DISPLAY and WAYLAND_DISPLAY are unset)" in capsys.readouterr().err


@pytest.mark.realtime  # its rate is measured: run alone (the README's test command)
def test_viewer_keeps_real_time_under_a_virtual_display():
    """``jaxcollab viewer`` under Xvfb (Mesa's software OpenGL): 1 kHz control in real
    time whatever the rendering speed (all due steps under one lock per frame)."""
    import json
    import os
    import shutil
    import subprocess
    import sys
    import time

    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        pytest.skip("no virtual display here (apt-get install -y xvfb)")
    display = f":{100 + os.getpid() % 400}"
    server = subprocess.Popen(
        [xvfb, display, "-screen", "0", "1024x768x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    # Headless first: what one control step costs on this machine (shared, maybe
    # loaded), so that the check is on the viewer, not on the machine's load.
    code = (
        "import json, time, mujoco; from jaxcollab import models; "
        "from jaxcollab.tools import viewer; "
        "m = mujoco.MjModel.from_xml_path(str(models.path())); d = mujoco.MjData(m); "
        "mujoco.mj_resetDataKeyframe(m, d, 0); p = viewer.ControlPath(m, data=d); "
        "pert = mujoco.MjvPerturb(); mujoco.mjv_defaultPerturb(pert); "
        "viewer.step(m, d, p, pert); t = time.perf_counter(); "
        "[viewer.step(m, d, p, pert) for _ in range(1000)]; "
        "cost = (time.perf_counter() - t) / 1000; "
        "s = viewer.run(models.path(), duration=5.0); "
        "print(json.dumps(dict(steps=s.steps, frames=s.frames, rtf=s.real_time_factor, "
        "time=s.data.time, step_s=cost)))"
    )
    try:
        time.sleep(1.0)
        env = {**os.environ, "DISPLAY": display}
        env.pop("MUJOCO_GL", None)
        run = subprocess.run(
            [sys.executable, "-X", "faulthandler", "-c", code],
            env=env,
            capture_output=True,
            text=True,
            timeout=600,
        )
    finally:
        server.terminate()
        server.wait(timeout=10)
    if run.returncode and "could not open a window" in run.stderr:
        pytest.skip(f"Xvfb runs but GLFW cannot use it: {run.stderr.strip()[-300:]}")
    lines = run.stdout.strip().splitlines()
    # A crash after the stats are printed is MuJoCo's GLFW teardown under Xvfb (seen
    # at times here, rc -11, no Python frame); the run itself completed.
    assert lines and lines[-1].startswith("{"), (run.returncode, run.stderr[-2000:])
    stats = json.loads(lines[-1])
    assert stats["steps"] == 5000 and stats["time"] == pytest.approx(5.0), "1 kHz control"
    assert stats["frames"] >= 3, "it redraws"
    reachable = min(1.0, 1e-3 / stats["step_s"])  # this machine's real-time factor, headless
    # Software OpenGL renders on the same (2, shared) cores: allow it half of them.
    assert stats["rtf"] > 0.5 * reachable, f"rendering must not slow the control: {stats}"
