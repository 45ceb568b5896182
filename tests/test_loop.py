"""The 1 kHz loop against the loopback robot (a separate process, UDP on 127.0.0.1):
the operator's motion gets done, and every injected fault brings the commands to zero
within the safety layer's deceleration bound.

Runs in both dtypes ``jaxcollab run`` offers (the test dtype). Timing is not asserted
beyond the watchdog's bounds, and nothing here depends on how fast a process starts:
faults are found by the measurements' sequence numbers, not by wall-clock windows.
"""

import json
import logging
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import jaxcollab as jc
from jaxcollab import safety
from jaxcollab.realtime import compiled_step, loop, protocol
from jaxcollab.realtime.bridge import UdpBridge

from helpers import DTYPE, MODELS

# A real 1 kHz loop against a robot process: run alone, not beside other tests
# (the README's test command runs the realtime tests in a serial pass of their own).
pytestmark = pytest.mark.realtime

DTYPE_NAME = np.dtype(DTYPE).name


def start_robot(duration, faults=""):
    """``jaxcollab robot-sim`` on a free port; returns the process and its address."""
    cmd = [sys.executable, "-m", "jaxcollab.cli", "robot-sim", "--port", "0"]
    cmd += ["--duration", str(duration), "--faults", faults]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    assert line.startswith("robot-sim listening on "), line
    host, port = line.split()[-1].rsplit(":", 1)
    return proc, (host, int(port))


def finish(proc):
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    return json.loads(out.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def compiled():
    robot = jc.load_robot(MODELS / "mobile_lwr4.xml")
    params = jc.ControllerParams.paper("operator", dtype=DTYPE)
    config = jc.ControllerConfig.paper("operator", deactivation_start="last", axis_distance="ray")
    state = jc.init(robot, params, robot.q_home, config)
    # A short tare: under load this process may tick at a few hundred hertz, and the
    # faults below come at fixed robot times (the tare itself: tests/test_safety.py).
    layer = safety.SafetyParams.create(DTYPE, tare_time=0.05)
    return compiled_step.CompiledStep(robot, params, state, config, DTYPE, safety=layer)


def within_acceleration_bound(step, rec, skip=()):
    """Every change of the commands sent, tick to tick, within the layer's bound (but at
    the ticks ``skip``: a robot restart, where the robot is at rest and the layer too)."""
    sp, ts = step.safety, step.config.ts
    dmax = np.r_[np.full(step.robot.nj, float(sp.qddot_max)), np.asarray(sp.base_acc_max)] * ts
    diffs = np.abs(np.diff(np.vstack([np.zeros(rec.command.shape[1]), rec.command]), axis=0))
    diffs[list(skip)] = 0
    return np.all(diffs <= dmax * (1 + 1e-4) + 1e-9), (diffs / dmax).max()


def test_loop_moves_the_robot_as_the_operator_pushes(compiled):
    proc, address = start_robot(duration=3.5)
    bridge = UdpBridge(address, compiled.robot.nj)
    try:
        # Generous watchdog bounds: this machine may be busy with other tests.
        cfg = loop.LoopConfig(stale_after=0.05, overrun_after=0.02, spin=2e-4)
        rec = loop.run(bridge, compiled, duration=3.0, config=cfg)
    finally:
        bridge.close()
    robot = finish(proc)
    goal, moved = np.array(robot["operator_goal_m"]), np.array(robot["tcp_moved_m"])
    assert robot["operator_done"], robot
    # The 1 N force deadband alone leaves up to 1/150 m against the hand's 150 N/m, and
    # a busy machine's stalls hold the robot a while (the layer's hold and ramp).
    assert robot["tcp_error_m"] < 0.03 and np.linalg.norm(moved - goal) < 0.2 * np.linalg.norm(
        goal
    ), robot
    # No command lost or corrupted on the way, none refused; no state refused either.
    assert robot["commands_accepted"] == bridge.seq and robot["commands_lost"] == 0
    assert not any(robot["commands_dropped"].values()) and not any(bridge.receiver.dropped.values())
    assert np.all(
        np.abs(rec.command[:, : compiled.robot.nj]) <= np.asarray(compiled.robot.qdot_max)
    )
    assert np.mean(rec.fault != 0) < 0.05, loop.summary(rec)


class OverrunOnce:
    """The compiled step, made to take ``extra`` seconds longer on call number ``at``."""

    def __init__(self, step, at, extra):
        self.step, self.at, self.extra, self.calls = step, at, extra, 0

    def __getattr__(self, name):
        return getattr(self.step, name)

    def __call__(self, x):
        self.calls += 1
        if self.calls == self.at:
            time.sleep(self.extra)
        return self.step(x)


def test_injected_faults_stop_within_the_bound(compiled, caplog):
    """Sporadic corrupt, truncated, duplicated and late packets; a NaN wrench; stamps
    0.1 s old; only garbage for 150 ms; a step that overruns; a robot restart with a
    straggler of its old session; then the robot falls silent. Each fault holds the
    commands (a category-2 stop within the acceleration bound, never a step); the
    restart is resynchronised; the silence ends at zero."""
    faults = (
        "corrupt_every=23,nan_wrench=0.8:0.9,stamp_lag=1.0:1.1,garbage=1.3:1.45,"
        "restart_at=1.7,silent_after=2.2"
    )
    proc, address = start_robot(duration=3.2, faults=faults)
    bridge = UdpBridge(address, compiled.robot.nj)
    # Bounds wide enough for a busy machine, below the faults' 100 ms and 50 ms.
    cfg = loop.LoopConfig(stale_after=0.05, overrun_after=0.03, spin=2e-4)
    step = OverrunOnce(compiled, at=500, extra=0.05)
    try:
        with caplog.at_level(logging.INFO, logger="jaxcollab.realtime.loop"):
            rec = loop.run(bridge, step, duration=2.8, config=cfg)
    finally:
        bridge.close()
    robot = finish(proc)
    injected, dropped = robot["injected"], bridge.receiver.dropped
    zero = ~rec.command.any(axis=1)
    held = rec.held != 0
    names = np.array(loop.FAULTS)[rec.fault]
    log = caplog.text

    # Every malformed packet was counted by its reason (less any lost on the way: a busy
    # machine can overflow the socket buffer); none was ever applied.
    extra = len(injected["duplicate"]) + len(injected["late"]) + len(injected["old_epoch"])
    sent = robot["state_sent_total"] + extra
    lost = sent - bridge.receiver.accepted - sum(dropped.values())
    assert 0 <= lost < 0.02 * sent, (lost, sent)
    injected["corrupt"] += injected["garbage"]
    for reason in protocol.REASONS:
        assert len(injected[reason]) - lost <= dropped[reason] <= len(injected[reason]), (
            reason,
            dropped,
            lost,
        )
        assert dropped[reason] > 0, (reason, dropped)
    restart = np.flatnonzero(names == "restart")
    assert restart.size == 1 and bridge.receiver.restarts == 1, restart
    # Across every fault: no command step beyond the acceleration bound.
    ok, worst = within_acceleration_bound(compiled, rec, skip=restart)
    assert ok, f"a command changed by {worst:.2f}x the acceleration bound"
    epoch1 = rec.seq >= 0
    first = np.arange(rec.n) < restart[0]
    bad = set(injected["corrupt"] + injected["truncated"])
    assert not bad & set(rec.seq[first & epoch1].tolist())

    # Between the operator's first push (robot time 0.3 s; past the 1 N deadband by ~0.5 s) and the first
    # fault, outside the tare: commands flowed (the robot was moving).
    f0 = min(injected["nan_wrench"])
    before = first & (rec.seq > 550) & (rec.seq < f0) & ~held
    assert before.sum() >= 20 and (~zero[before]).mean() > 0.9, (before.sum(), loop.summary(rec))

    # The NaN wrench: every tick that saw one is a fault and held; it stops in bound.
    nan = first & np.isin(rec.seq, injected["nan_wrench"])
    assert nan.any() and np.all(names[nan] == "nonfinite") and held[nan].all()
    assert "watchdog: nonfinite" in log and "non-finite measurement" in log

    # Old stamps: seen as stale on the robot's clock, though they arrived on time.
    lag = first & np.isin(rec.seq, injected["stamp_lag"])
    assert lag.any() and np.all(names[lag] == "stale") and held[lag].all()

    # The overrun: the tick after it is held.
    over = np.flatnonzero(names == "overrun")
    assert over.size >= 1 and held[over[0] + 1]
    assert "watchdog: overrun" in log and "the step took" in log

    # Garbage only: stale from stale_after on, held.
    stale = rec.age > cfg.stale_after
    assert np.all(names[stale] != "none") and held[stale].all()
    g0 = min(injected["garbage"])
    assert (stale & first & (rec.seq < g0) & (rec.seq >= g0 - 5)).any(), "garbage not stale"
    assert "watchdog: stale" in log and "'corrupt'" in log

    # The restart: resynchronised (new seqs accepted), the controller restarted.
    assert "the robot restarted" in log
    assert rec.seq[restart[0]] < 10 and (rec.seq[restart[0] :] > 0).all()
    # Silence: stale to the end, and at zero by then.
    assert stale[-10:].all() and held[-10:].all() and zero[-10:].all()


def test_cli_run_stops_cleanly_on_sigterm(tmp_path):
    """``jaxcollab run`` against ``jaxcollab robot-sim``, in the test dtype: SIGTERM
    mid-run brings the commands to zero, then ends with exit status 0 and the summary
    (with what it applied)."""
    proc, (host, port) = start_robot(duration=60.0)
    cmd = [sys.executable, "-m", "jaxcollab.cli", "run", "--robot", f"{host}:{port}"]
    cmd += ["--dtype", DTYPE_NAME]
    log = tmp_path / "run.log"
    with open(log, "w") as err:
        run = subprocess.Popen(
            cmd + ["--duration", "30"], stdout=subprocess.PIPE, stderr=err, text=True
        )
    try:
        deadline = time.monotonic() + 60
        while "loop: running" not in log.read_text() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.5)
        run.send_signal(signal.SIGTERM)
        out, _ = run.communicate(timeout=30)
    finally:
        run.kill()
    proc.send_signal(signal.SIGTERM)
    robot = finish(proc)
    assert run.returncode == 0, log.read_text()
    report = json.loads(out.strip().splitlines()[-1])
    assert 0 < report["ticks"] < 20000 and report["commands_sent"] == robot["commands_accepted"]
    assert "stop requested" in log.read_text() and "applied: " in log.read_text()
    assert report["dtype"] == DTYPE_NAME and report["safety_layer"] and report["pinned_core"] >= 0
    assert robot["last_command"] == [0.0] * 10
