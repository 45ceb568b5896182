"""The 1 kHz loop against the loopback robot (a separate process, UDP on 127.0.0.1),
asserted on every command the robot received (``robot-sim --record``): the operator's
motion gets done; every injected fault, scripted or at random, stops the arm within the
acceleration bound and holds it until the hand is off and a resume comes; what is sent
stays within the velocity limits, the speed caps, the joint limits and d_min; SIGTERM
ramps the commands down.

Runs in both dtypes ``jaxcollab run`` offers (the test dtype). Timing is not asserted
beyond the watchdog's bounds, and nothing here depends on how fast a process starts:
faults are found by the measurements' sequence numbers and the robot's own clock.
"""

import json
import logging
import signal
import subprocess
import sys
import time

import numpy as np
import props
import pytest
import test_hardware

import jaxcollab as jc
from jaxcollab import hardware, safety
from jaxcollab.realtime import compiled_step, loop, protocol
from jaxcollab.realtime.bridge import UdpBridge

from helpers import DTYPE, MODELS

# A real 1 kHz loop against a robot process: run alone, not beside other tests
# (the README's test command runs the realtime tests in a serial pass of their own).
pytestmark = pytest.mark.realtime

DTYPE_NAME = np.dtype(DTYPE).name
TIMEOUT = 0.1  # the robot's command timeout here: a busy machine stalls for tens of ms
# An operator that waits for the tare, then pulls the tool about for a few seconds.
WANDER = "0:0:0:0;1.0:0:0:0;2.0:0.08:0.04:0;3.0:0.08:-0.04:0.03;4.0:0:0:0;5.0:0.05:0.05:0"


def start_robot(duration, faults="", tmp_path=None, operator="", seed=0):
    """``jaxcollab robot-sim`` on a free port; the process, its address, its record."""
    record = None if tmp_path is None else tmp_path / "robot.npz"
    cmd = [sys.executable, "-m", "jaxcollab.cli", "robot-sim", "--port", "0"]
    cmd += ["--duration", str(duration), "--faults", faults, "--cmd-timeout", str(TIMEOUT)]
    cmd += ["--operator", operator, "--seed", str(seed)]
    cmd += [] if record is None else ["--record", str(record)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    assert line.startswith("robot-sim listening on "), line
    host, port = line.split()[-1].rsplit(":", 1)
    return proc, (host, int(port)), record


def finish(proc, record=None):
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    report = json.loads(out.strip().splitlines()[-1])
    return report, (None if record is None else dict(np.load(record)))


@pytest.fixture(scope="module")
def robot():
    return jc.load_robot(MODELS / "mobile_lwr4.xml")


@pytest.fixture(scope="module")
def lwr(robot):
    return robot


compiled = test_hardware.compiled  # the fixture


@pytest.fixture(scope="module")
def compiled_auto(robot):
    """The stop resets by itself once clear (``--reset auto``): on a busy machine the
    loop's own stalls are faults too, and this test is about the motion."""
    params = jc.ControllerParams.paper("operator", dtype=DTYPE)
    config = jc.ControllerConfig.paper("operator", axis_distance="ray", object_limits=True)
    state = jc.init(robot, params, robot.q_home, config)
    sp = safety.SafetyParams.create(DTYPE, robot, manual_reset=0.0)
    return compiled_step.CompiledStep(robot, params, state, config, DTYPE, safety=sp)


def config(**kw):
    """Watchdog bounds wide enough for a busy machine, below the faults' windows."""
    return loop.LoopConfig(
        stale_after=0.05, overrun_after=0.03, spin=2e-4, robot_timeout=TIMEOUT, **kw
    )


def within_bounds(step, rec):
    got = props.received_violations(step.robot, step.safety, rec)
    assert got["acceleration"] <= 1 + 1e-6, got
    assert got["speed"] <= 1 + 1e-6 and got["velocity"] <= 1 + 1e-9, got
    assert got["position"] <= 1e-9 and got["gap"] >= -1e-6, got
    return got


def test_loop_moves_the_robot_as_the_operator_pushes(compiled_auto):
    proc, address, _ = start_robot(duration=4.5)
    bridge = UdpBridge(address, compiled_auto.robot.nj)
    try:
        rec = loop.run(bridge, compiled_auto, duration=4.0, config=config())
    finally:
        bridge.close()
    robot, _ = finish(proc)
    goal, moved = np.array(robot["operator_goal_m"]), np.array(robot["tcp_moved_m"])
    assert robot["operator_done"], robot
    # The 1 N force deadband alone leaves up to 1/150 m against the hand's 150 N/m, and
    # a busy machine's stalls hold the robot a while (the layer's hold and ramp).
    assert robot["tcp_error_m"] < 0.03, robot
    assert np.linalg.norm(moved - goal) < 0.2 * np.linalg.norm(goal), robot
    # No command lost or corrupted on the way, none refused; no state refused either.
    assert robot["commands_accepted"] == bridge.seq and robot["commands_lost"] == 0
    assert not any(robot["commands_dropped"].values()) and not any(bridge.receiver.dropped.values())
    assert np.mean(rec.fault != 0) < 0.05 and not rec.checks.any(), loop.summary(rec)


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


def test_injected_faults_stop_within_the_bound(compiled, caplog, tmp_path):
    """Sporadic corrupt, truncated, duplicated and late packets throughout; then, each
    followed by the operator letting go and a resume: a NaN wrench; stamps 0.1 s old;
    only garbage for 150 ms; a step that overruns; a robot restart with a straggler of
    its old session (its re-tare, with the hand off); a 1e100 N spike; then the robot
    falls silent. On every command the robot received: within the acceleration bound
    (the restart's tick included), the speed caps and the limits; each fault held the
    commands until its resume; the silence ends at zero."""
    faults = (
        "corrupt_every=23,nan_wrench=1.5:1.55,release=1.7:2.2,resume_at=2.0,"
        "stamp_lag=2.5:2.6,release=2.7:3.1,resume_at=2.9,"
        "garbage=3.3:3.45,release=3.6:4.0,resume_at=3.8,"
        "restart_at=4.3,release=4.3:5.0,resume_at=4.9,"
        "spike=5.4:5.42,release=5.6:6.0,resume_at=5.8,silent_after=6.5"
    )
    proc, address, record = start_robot(7.3, faults, tmp_path, WANDER)
    bridge = UdpBridge(address, compiled.robot.nj, stale_after=0.05)
    step = OverrunOnce(compiled, at=1200, extra=0.05)
    try:
        with caplog.at_level(logging.INFO, logger="jaxcollab.realtime.loop"):
            rec = loop.run(bridge, step, duration=6.9, config=config())
    finally:
        bridge.close()
    robot, received = finish(proc, record)
    injected, dropped = robot["injected"], bridge.receiver.dropped
    log = caplog.text

    # Every malformed packet was counted by its reason (less any lost on the way: a busy
    # machine can overflow the socket buffer); none was ever applied.
    extra = len(injected["duplicate"]) + len(injected["late"]) + len(injected["old_epoch"])
    sent = robot["state_sent_total"] + extra + len(injected["resume"])
    lost = sent - bridge.receiver.accepted - sum(dropped.values())
    lost -= bridge.resume_receiver.accepted
    assert 0 <= lost < 0.02 * sent, (lost, sent)
    injected["corrupt"] += injected["garbage"]
    for reason in protocol.REASONS:
        assert len(injected[reason]) - lost <= dropped[reason] <= len(injected[reason]), (
            reason,
            dropped,
            lost,
        )
        assert dropped[reason] > 0, (reason, dropped)

    # On every command received: no step, no cap, no limit passed; and it moved.
    got = within_bounds(compiled, received)
    assert got["moving"] > 200, got
    for text in (
        "watchdog: nonfinite", "watchdog: stale", "watchdog: overrun", "the robot restarted",
        "tare: started", "tare: done", "protective stop latched", "resume at",
        "implausible measurement", "wrench_range" if DTYPE == np.float64 else "nonfinite",
    ):  # fmt: skip
        assert text in log, text
    assert bridge.receiver.restarts == 1 and bridge.resumes == 5
    # Between each fault and its resume the robot received only zeros once stopped.
    t, cmd = received["t"], np.abs(received["command"]).max(axis=1)
    for fault_t, resume_t in ((1.5, 2.0), (3.3, 3.8), (5.4, 5.8)):
        hold = (t > fault_t + 0.3) & (t < resume_t)
        assert hold.any() and not cmd[hold].any(), (fault_t, cmd[hold].max())
    # The restart's tick, where the step was (10x): the arm moved when the restart came.
    at = np.searchsorted(t, 4.3)
    step_max = np.asarray(safety.step_max(compiled.robot, compiled.safety, 1e-3))
    assert (np.abs(received["command"][at - 5 : at]) / step_max).max() > 2, "moving at 4.3 s"
    # Silence: stale to the end, held, and the last commands zero.
    names = np.array(hardware.WATCHDOG)[rec.fault]
    assert np.all(names[-10:] == "stale") and not rec.command[-10:].any()


@pytest.mark.parametrize("seed", [0])
def test_random_faults_against_the_robot(compiled, tmp_path, seed):
    """A random sequence of every fault the loopback robot knows (the link's, the
    sensor's, the drives'), each followed by the hand let go and a resume, against the
    real loop: every command the robot received within the bounds."""
    rng = np.random.default_rng(seed)
    kinds = ["nan_wrench", "stamp_lag", "garbage", "spike", "saturate", "q_jump", "q_frozen"]
    kinds += ["wrench_frozen", "ignore_commands", "stamp_future", "restart_at"]
    items, t = ["corrupt_every=37"], 1.6
    for kind in rng.choice(kinds, 4, replace=False):
        window = f"{t:.3f}:{t + rng.uniform(0.05, 0.2):.3f}"
        items.append(f"{kind}={window if kind in _WINDOWS else f'{t:.3f}'}")
        items += [f"release={t + 0.3:.3f}:{t + 0.9:.3f}", f"resume_at={t + 0.7:.3f}"]
        t += 1.2
    proc, address, record = start_robot(t + 0.8, ",".join(items), tmp_path, WANDER, seed)
    bridge = UdpBridge(address, compiled.robot.nj, stale_after=0.05)
    try:
        loop.run(bridge, compiled, duration=t + 0.4, config=config())
    finally:
        bridge.close()
    _, received = finish(proc, record)
    got = within_bounds(compiled, received)
    assert got["moving"] > 200, (got, items)


_WINDOWS = {"nan_wrench", "stamp_lag", "garbage", "saturate", "q_frozen", "wrench_frozen", "spike"}
_WINDOWS |= {"ignore_commands"}


def test_cli_run_stops_cleanly_on_sigterm(tmp_path, robot, prelude=""):
    """``jaxcollab run --params FILE --safety FILE`` against ``jaxcollab robot-sim``, in the
    test dtype: it logs what it applied (the object bound on, the files), and SIGTERM while
    the arm moves brings the commands the robot received down within the acceleration
    bound (with the stop ramp removed this fails: docs/testing.md), then ends with exit
    status 0 and the summary. ``prelude``: Python run in the process before ``run`` (a
    mutation, tests/test_mutations.py)."""
    # A slow pull from 1 s to 9 s: the arm still moves when SIGTERM comes, however late
    # a busy machine starts the loop or holds it by its watchdog.
    pull = "0:0:0:0;1:0:0:0;9:0.6:0:0"
    proc, (host, port), record = start_robot(60.0, "", tmp_path, pull)
    params = tmp_path / "params.json"
    params.write_text((MODELS.parent / "hardware" / "params.example.json").read_text())
    main = f"{prelude}\nimport sys\nfrom jaxcollab import cli\nsys.exit(cli.main())"
    cmd = [sys.executable, "-c", main, "run", "--robot", f"{host}:{port}"]
    cmd += ["--dtype", DTYPE_NAME, "--params", str(params), "--reset", "auto"]
    cmd += ["--safety", str(MODELS.parent / "hardware" / "safety.example.json")]
    cmd += ["--robot-timeout", str(TIMEOUT), "--duration", "30"]
    # Wide watchdog bounds: on a busy machine robot-sim's packets come 50 ms late for
    # seconds at a time, and the arm must be moving when SIGTERM comes.
    cmd += ["--stale-after", "0.3", "--overrun-after", "0.1"]
    log = tmp_path / "run.log"
    with open(log, "w") as err:
        run = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True)
    try:
        deadline = time.monotonic() + 90
        while "loop: running" not in log.read_text() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(3.0)
        run.send_signal(signal.SIGTERM)
        out, _ = run.communicate(timeout=30)
    finally:
        run.kill()
    proc.send_signal(signal.SIGTERM)
    robot_report, received = finish(proc, record)
    text = log.read_text()
    assert run.returncode == 0, text
    report = json.loads(out.strip().splitlines()[-1])
    assert (
        0 < report["ticks"] < 40000 and report["commands_sent"] == robot_report["commands_accepted"]
    )
    assert "stop requested" in text and "applied: " in text
    assert report["dtype"] == DTYPE_NAME and report["safety_layer"] and report["pinned_core"] >= 0
    assert report["object_limits"] is True and report["params"] == str(params)
    example = json.loads(params.read_text())  # the run records the values it used
    used = report["params_values"]
    assert set(used) == set(example) | {"axis_tol"}
    for k, v in example.items():
        np.testing.assert_allclose(used[k], v, rtol=1e-6, err_msg=k)
    assert report["safety"].endswith("safety.example.json") and report["reset"] == "auto"
    sp = safety.SafetyParams.create(DTYPE, robot)
    got = props.received_violations(robot, sp, received)
    assert got["acceleration"] <= 1 + 1e-6, got
    stop = float(text.split("stop requested at t=")[1].split(" s")[0])
    cmd = np.abs(received["command"]).max(axis=1)
    assert cmd[-600:].max() > 0.01, ("the arm moved when SIGTERM came", report, text[-2000:])
    assert robot_report["last_command"] == [0.0] * 10 and stop > 1.0
