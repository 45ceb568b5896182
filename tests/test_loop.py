"""The 1 kHz loop against the loopback robot (a separate process, UDP on 127.0.0.1):
the operator's motion gets done, and every injected fault ends in zero commands.

Run in the float64 pass only (the hardware path computes in float64; dtype does not
change what is tested here). Timing is not asserted beyond the watchdog's bounds.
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
from jaxcollab.realtime import compiled_step, loop, protocol
from jaxcollab.realtime.bridge import UdpBridge

from helpers import MODELS, X64

pytestmark = pytest.mark.skipif(not X64, reason="the hardware path runs in float64 (x64 pass)")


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
    params = jc.ControllerParams.paper("operator")
    config = jc.ControllerConfig.paper("operator", deactivation_start="last")
    state = jc.init(robot, params, robot.q_home, config)
    return compiled_step.CompiledStep(robot, params, state, config)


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
    assert robot["tcp_error_m"] < 0.015 and np.linalg.norm(moved - goal) < 0.2 * np.linalg.norm(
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


def test_injected_faults_give_zero_commands(compiled, caplog):
    """Sporadic corrupt, truncated, duplicated and late packets; a NaN wrench; only
    garbage for 150 ms; a step that overruns; then the robot falls silent."""
    faults = "corrupt_every=23,nan_wrench=0.8:0.9,garbage=1.3:1.45,silent_after=2.0"
    proc, address = start_robot(duration=3.0, faults=faults)
    bridge = UdpBridge(address, compiled.robot.nj)
    cfg = loop.LoopConfig(stale_after=0.02, overrun_after=0.02, spin=2e-4)
    step = OverrunOnce(compiled, at=500, extra=0.05)
    try:
        with caplog.at_level(logging.WARNING, logger="jaxcollab.realtime.loop"):
            rec = loop.run(bridge, step, duration=2.5, config=cfg)
    finally:
        bridge.close()
    robot = finish(proc)
    injected, dropped = robot["injected"], bridge.receiver.dropped
    zero = ~rec.command.any(axis=1)
    names = np.array(loop.FAULTS)[rec.fault]
    log = caplog.text

    # Every malformed packet was counted by its reason (less any lost on the way: a busy
    # machine can overflow the socket buffer); none was ever applied.
    sent = robot["state_sent"] + len(injected["duplicate"]) + len(injected["late"])
    lost = sent - bridge.receiver.accepted - sum(dropped.values())
    assert 0 <= lost < 0.02 * sent, (lost, sent)
    injected["corrupt"] += injected["garbage"]
    for reason in protocol.REASONS:
        assert len(injected[reason]) - lost <= dropped[reason] <= len(injected[reason]), (
            reason,
            dropped,
            lost,
        )
        assert dropped[reason] > 0
    bad = set(injected["corrupt"] + injected["truncated"])
    assert not bad & set(rec.seq.tolist())

    # The NaN wrench: zero commands at every tick that saw one.
    nan = np.isin(rec.seq, injected["nan_wrench"])
    assert nan.any() and np.all(names[nan] == "nonfinite") and zero[nan].all()
    assert "watchdog: nonfinite" in log and "non-finite measurement" in log

    # The overrun: its command was replaced by zero.
    over = names == "overrun"
    assert over.sum() >= 1 and zero[over].all()
    assert "watchdog: overrun" in log and "the step took" in log

    # Garbage only, then silence: zero commands from stale_after on, at every tick.
    stale = rec.age > cfg.stale_after
    assert np.all(names[stale] == "stale") and zero[stale].all()
    g0, g1 = min(injected["garbage"]), max(injected["garbage"])
    assert (stale & (rec.seq < g0) & (rec.seq >= g0 - 5)).any(), "garbage window not stale"
    assert (stale & (rec.seq > g1)).any() and stale[-10:].all() and zero[-10:].all()
    assert "watchdog: stale" in log and "'corrupt'" in log
    # Outside the faults, commands flowed (the robot was moving).
    assert (~zero[rec.start < 0.7]).mean() > 0.9


def test_cli_run_stops_cleanly_on_sigterm(tmp_path):
    """``jaxcollab run`` against ``jaxcollab robot-sim``: SIGTERM mid-run ends the loop
    with zero commands, exit status 0 and the timing summary."""
    proc, (host, port) = start_robot(duration=60.0)
    cmd = [sys.executable, "-m", "jaxcollab.cli", "run", "--robot", f"{host}:{port}"]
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
    assert "stop requested" in log.read_text()
    assert robot["last_command"] == [0.0] * 10
