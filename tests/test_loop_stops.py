"""How the 1 kHz loop ends and stalls, with a stand-in robot and a stand-in step (no
UDP, no JAX): whatever ends the loop (the end of the run, SIGTERM, an exception) the
commands the robot receives come down within the acceleration bound; after a stall
longer than the robot's command timeout they restart from zero (docs/safety.md)."""

import time

import numpy as np
import pytest

from jaxcollab import hardware, safety
from jaxcollab.realtime import loop
from jaxcollab.realtime.bridge import Measurement

# The loop runs against the wall clock: the serial realtime pass runs these (at -n 2 on
# a loaded machine a run saw fewer than 40 ticks a second).
pytestmark = pytest.mark.realtime

TS = 1e-3
ROBOT_TIMEOUT = 0.02


class Robot:
    """Answers with a fresh measurement each read; records every command received, and
    what it applied before it (zero after ROBOT_TIMEOUT without a command)."""

    def __init__(self, robot, timeout=ROBOT_TIMEOUT):
        self.q, self.timeout = np.asarray(robot.q_home, float), timeout
        self.seq, self.received, self.applied, self.last = 0, [], np.zeros(10), None

    def read(self):
        self.seq += 1
        now = time.monotonic()
        return Measurement(1, self.seq, now, now, now, self.q, np.zeros(3), np.zeros(6))

    def send(self, qdot, xdot_base):
        now = time.monotonic()
        if self.last is not None and now - self.last > self.timeout:
            self.applied = np.zeros(10)  # the robot stopped by itself
        cmd = np.r_[qdot, xdot_base]
        self.received.append((self.applied.copy(), cmd))
        self.applied, self.last = cmd, now

    def worst(self, bound):
        """The largest change, over the bound, of a command from what was applied."""
        return max(np.max(np.abs(c - a) / bound) for a, c in self.received)


class Step:
    """The layer's contract: toward a constant command while the watchdog is quiet, to
    zero at the bound on any fault; from zero after a stall. ``fail_at``: raise there;
    ``sleep_at``: stall there."""

    def __init__(self, robot, fail_at=None, sleep_at=None):
        self.robot, self.shape = robot, (robot.nj + 21,)
        self.safety = safety.SafetyParams.create(float, robot)
        self.bound = np.asarray(safety.step_max(robot, self.safety, TS))
        self.cmd, self.calls, self.codes = np.zeros(10), 0, []
        self.fail_at, self.sleep_at = fail_at, sleep_at

    def start(self, q0):
        self.cmd[:] = 0

    def restart(self, q0):
        pass

    def __call__(self, x):
        self.calls += 1
        if self.calls == self.fail_at:
            raise RuntimeError("the step failed")
        if self.calls == self.sleep_at:
            time.sleep(0.05)
        code = int(x[-3])
        self.codes.append(code)
        if code == hardware.STALL:
            self.cmd[:] = 0
        target = np.where(code == 0, np.r_[np.full(7, 0.3), 0.1, 0.1, 0.2], 0)
        d = target - self.cmd
        self.cmd = self.cmd + d / max(1.0, float(np.max(np.abs(d) / self.bound)))
        y = np.zeros(self.robot.nj + 15)
        y[:10], y[16] = self.cmd, 1.0
        return y


def run(lwr, step, duration=0.4, **cfg):
    robot = Robot(lwr, cfg["robot_timeout"])
    config = loop.LoopConfig(spin=2e-4, stale_after=1.0, overrun_after=1.0, **cfg)
    try:
        loop.run(robot, step, duration=duration, config=config)
    except RuntimeError:
        pass
    return robot


@pytest.mark.parametrize("stop_timeout", [2.0, 0.0])
def test_the_end_of_the_run_ramps_the_commands_down(lwr, stop_timeout):
    """The issue: the end of --duration mid-push stepped the commands to zero (9.9x).
    Now the run ends as a stop does: through the step's ramp, and whatever is left
    (``stop_timeout`` 0: all of it) by the loop's own ramp; then zero."""
    step = Step(lwr)
    robot = run(lwr, step, robot_timeout=1.0, stop_timeout=stop_timeout)
    assert np.abs(robot.received[-40][1]).max() > 0.1 or stop_timeout, "moving near the end"
    assert robot.worst(step.bound) <= 1 + 1e-9 and not robot.received[-1][1].any()


def test_an_exception_ramps_the_commands_down(lwr):
    """The step raises mid-run: the loop ramps the last command down itself, in bound."""
    step = Step(lwr, fail_at=300)
    robot = run(lwr, step, duration=2.0, robot_timeout=1.0)
    assert len(robot.received) < 1500 and np.abs(robot.received[290][1]).max() > 0.2
    assert robot.worst(step.bound) <= 1 + 1e-9 and not robot.received[-1][1].any()


def test_after_a_stall_longer_than_the_robot_timeout_commands_restart_from_zero(lwr):
    """The issue: after a loop stall beyond the robot's 20 ms command timeout the robot
    had zeroed and the old command came back at up to 16.5x, with no fault. Now the
    tick after says ``stall`` and the commands restart from zero."""
    step = Step(lwr, sleep_at=60)
    robot = run(lwr, step, duration=0.5, robot_timeout=ROBOT_TIMEOUT)
    assert step.codes[60] == hardware.STALL, step.codes[55:65]  # the call after the stall
    assert robot.worst(step.bound) <= 1 + 1e-9


def test_run_cannot_turn_the_layer_off(capsys):
    """``jaxcollab run --no-safety`` is gone: refused before anything starts."""
    from jaxcollab import cli

    with pytest.raises(SystemExit) as e:
        cli.main(["run", "--no-safety"])
    assert e.value.code == 2 and "unrecognized arguments: --no-safety" in capsys.readouterr().err
