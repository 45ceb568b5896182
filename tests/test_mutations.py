"""Each safety, removed, makes its test fail (docs/testing.md lists these mutations).

A mutation monkeypatches one stage of the layer, the loop or the clock map off; the
test that guards it is then run and must fail (or its property check must count
violations). The checks build their functions afresh, so the patched stage is traced.
In float64 only: they show the tests can fail, which does not depend on the dtype.
"""

import jax.numpy as jnp
import numpy as np
import props
import pytest
import test_hardware
import test_loop
import test_loop_stops
import test_protocol
import test_sensing

import jaxcollab as jc
from jaxcollab import hardware, safety, sensing
from jaxcollab.realtime import compiled_step, loop, protocol
from jaxcollab.sim import faults

from helpers import DTYPE, X64

pytestmark = pytest.mark.skipif(not X64, reason="shows the tests can fail; dtype-independent")
sp = test_sensing.sp  # the fixture (lwr: conftest.py)


FAST = dict(v_tcp_max=10.0, w_tcp_max=10.0, v_point_max=10.0)


def test_rate_limiter_removed(lwr, sp, monkeypatch):
    monkeypatch.setattr(safety, "rate_limit", lambda cmd, target, *a: target)
    assert props.commands_property(lwr, sp, n_cases=8)["acceleration"] > 0


def test_joint_braking_inside_the_rate_box_removed(lwr, monkeypatch):
    """Only the target's joint bound left (ahead of a rate limiter that lags it)."""
    monkeypatch.setattr(safety, "brake_joints", lambda c, lo, hi: c)
    fast = safety.SafetyParams.create(DTYPE, lwr, **FAST)
    assert props.commands_property(lwr, fast)["position"] > 0


def test_speed_caps_removed(lwr, sp, monkeypatch):
    monkeypatch.setattr(safety, "cap_scale", lambda pts, c: 1.0)
    monkeypatch.setattr(safety, "brake_caps", lambda c, *a: c)
    assert props.commands_property(lwr, sp, n_cases=8)["speed"] > 0


def test_object_bound_removed(lwr, monkeypatch):
    monkeypatch.setattr(safety, "scale_to_objects", lambda J, qdot, *a: (qdot, 1.0))
    monkeypatch.setattr(safety, "brake_objects", lambda c, *a: c)
    gap, _, _ = props.objects_property(lwr, safety.SafetyParams.create(DTYPE, lwr, **FAST))
    assert gap < -0.01


@pytest.mark.parametrize(
    "stage, kind",
    [
        ("wrench_in_range", "spike"),
        ("wrench_rate_ok", "wrench_jump"),
        ("joint_rate_ok", "q_jump"),
        ("joint_stuck", "q_stuck"),
        ("wrench_stuck", "wrench_stuck"),
        ("not_following", "not_following"),
    ],
)
def test_plausibility_check_removed(lwr, sp, monkeypatch, stage, kind):
    passes = stage.endswith("_ok") or stage == "wrench_in_range"
    monkeypatch.setattr(sensing, stage, lambda *a: jnp.asarray(passes))
    with pytest.raises(AssertionError):
        test_sensing.test_implausible_measurements_are_faults(lwr, sp, kind, 200)


def test_tare_bounds_removed(lwr, sp, monkeypatch):
    """A tare that accepts any window learns the 20 N hand."""
    monkeypatch.setattr(sensing, "tare_verdict", lambda *a: (True, True))
    with pytest.raises(AssertionError, match="no tare while the hand presses"):
        test_sensing.test_tare_under_a_20N_hand_refuses_and_holds(lwr, sp)


def test_retare_bound_removed(lwr, sp, monkeypatch):
    """A re-tare after a restart judged as a first tare learns a 5 N pull."""
    verdict = sensing.tare_verdict
    monkeypatch.setattr(
        sensing, "tare_verdict", lambda p, sp, m, b, again: verdict(p, sp, m, b, False)
    )
    with pytest.raises(AssertionError):
        test_sensing.test_no_retare_while_a_force_is_applied(lwr, sp)


def test_latch_removed(lwr, monkeypatch):
    """A stop that resets once clear (the old behaviour) under the manual rule."""
    monkeypatch.setattr(hardware, "reset_allowed", lambda sp, settled, taring, r: settled & ~taring)
    with pytest.raises(AssertionError):
        test_hardware.test_auto_reset_resumes_once_clear(lwr)


@pytest.mark.realtime  # test_loop_stops' wall-clock loop
def test_stop_ramp_removed(lwr, monkeypatch):
    """The loop ends at once on a stop, or on an exception, and sends zeros, as before."""
    zeros = lambda robot_io, cmd, step, period: robot_io.send(np.zeros(7), np.zeros(3))
    monkeypatch.setattr(loop, "ramp_down", zeros)
    with pytest.raises(AssertionError):
        test_loop_stops.test_the_end_of_the_run_ramps_the_commands_down(lwr, 0.0)
    with pytest.raises(AssertionError):
        test_loop_stops.test_an_exception_ramps_the_commands_down(lwr)


def test_restart_zeroes_the_command(lwr, monkeypatch):
    """A robot restart that zeroes the layer's command (as before: a 10x step)."""
    restarted = hardware.restarted
    zeroed = lambda f, q0: restarted(f, q0)._replace(cmd=jnp.zeros_like(f.cmd))
    monkeypatch.setattr(hardware, "restarted", zeroed)
    params = jc.ControllerParams.paper("operator", dtype=DTYPE)
    config = jc.ControllerConfig.paper("operator", axis_distance="ray", object_limits=True)
    state = jc.init(lwr, params, lwr.q_home, config)
    step = compiled_step.CompiledStep(lwr, params, state, config, DTYPE)
    with pytest.raises(AssertionError, match=r"^\(np\.int64\(800\), "):  # at the restart
        test_hardware.test_every_fault_stops_within_the_bound_and_waits_for_the_reset(
            step, "restart"
        )


def test_sweep_timeout_in_float_seconds(monkeypatch):
    """The sweep's robot timeout judged in float seconds (as before: one copy of it, fused
    into a multiply-add, restarted the loop from zero while the robot still moved)."""
    seconds = lambda k, k_sent, ts: k * ts - k_sent * ts > faults.ROBOT_TIMEOUT
    monkeypatch.setattr(faults, "timed_out", seconds)
    with pytest.raises(AssertionError):
        test_hardware.test_the_sweeps_robot_timeout_is_judged_in_ticks()


#: The stop ramp removed in ``jaxcollab run``'s own process, as above.
NO_RAMP = """import functools
import numpy as np
from jaxcollab.realtime import loop
loop.ramp_down = lambda robot_io, cmd, step, period: robot_io.send(np.zeros(7), np.zeros(3))
loop.LoopConfig = functools.partial(loop.LoopConfig, stop_timeout=0.0)"""


@pytest.mark.realtime
def test_stop_ramp_removed_in_run(lwr, tmp_path):
    """SIGTERM to ``jaxcollab run`` then ends the loop at once and sends zeros: a step."""
    with pytest.raises(AssertionError, match="'acceleration'"):
        test_loop.test_cli_run_stops_cleanly_on_sigterm(tmp_path, lwr, NO_RAMP)


@pytest.mark.realtime  # test_loop_stops' wall-clock loop
def test_stall_restart_removed(lwr, monkeypatch):
    monkeypatch.setattr(loop, "robot_stopped", lambda now, sent, cfg: False)
    with pytest.raises(AssertionError):
        test_loop_stops.test_after_a_stall_longer_than_the_robot_timeout_commands_restart_from_zero(
            lwr
        )


def test_future_stamps_believed(monkeypatch):
    """A clock map that takes every stamp: one stamp 0.5 s ahead locks the session."""
    monkeypatch.setattr(protocol.ClockMap, "__init__", _believing)
    with pytest.raises(AssertionError):
        test_protocol.test_one_future_stamp_is_refused_and_does_not_lock_the_session()


_init = protocol.ClockMap.__init__


def _believing(self, *a, **kw):
    _init(self, *a, **kw)
    self.future, self.resync = np.inf, np.inf
