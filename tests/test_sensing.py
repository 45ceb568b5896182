"""The measurement side of the safety layer (docs/safety.md): the tare cannot learn a
push, and implausible measurements are faults, while a real, noisy signal is not."""

import numpy as np
import pytest
from props import TS, sensor_detects, sensor_run, tare_case

from jaxcollab import safety, sensing

from helpers import DTYPE

TARE = {name: i for i, name in enumerate(sensing.TARE)}


@pytest.fixture(scope="module")
def sp(lwr):
    return safety.SafetyParams.create(DTYPE, lwr)


def test_tare_learns_the_bias_over_a_window_of_robot_time(lwr, sp):
    """The bias is the mean over tare_time of the robot's time (dt per sample): at
    2 ms a sample, 0.2 s is 100 samples, whatever the loop's own rate."""
    h, q, bias = tare_case(lwr, push=0.0)
    out = sensor_run(sp, lwr, h, q, dt=2e-3)
    done = np.flatnonzero(out.tare == TARE["done"])[0]
    assert 99 <= done <= 101, done
    assert not np.any(out.h_ext[:done]), "the step sees zero while taring"
    np.testing.assert_allclose(out.h_ext[done + 50 :], 0, atol=1e-12)  # noise < deadband


def test_tare_under_a_20N_hand_refuses_and_holds(lwr, sp):
    """The issue's case: a 20 N hand during the tare became the bias, and the arm drove
    itself 618 mm once the hand let go. Now the tare refuses (the mean is beyond
    tare_force_max) and keeps refusing while the hand stays; after the release it
    learns the sensor's own bias, and the hand's absence reads as no force."""
    h, q, bias = tare_case(lwr, push=20.0, release=800)
    out = sensor_run(sp, lwr, h, q)
    assert np.all(out.tare[:800] != TARE["done"]), "no tare while the hand presses"
    assert np.sum(out.tare[:800] == TARE["refused_bias"]) >= 3, "refused, window after window"
    done = np.flatnonzero(out.tare == TARE["done"])[0]
    assert 800 < done < 800 + 260, done
    assert not np.any(out.h_ext[done + 50 :]), "no phantom force after the release"


def test_tare_refuses_a_push_that_starts_during_the_window(lwr, sp):
    """A push rising from 0 to 8 N (under tare_force_max) is not steady: refused."""
    h, q, _ = tare_case(lwr, push=8.0, release=600, ramp=True)
    out = sensor_run(sp, lwr, h, q)
    assert np.any(out.tare[:600] == TARE["refused_spread"])
    assert np.flatnonzero(out.tare == TARE["done"])[0] > 600


def test_tare_only_with_the_robot_at_rest(lwr, sp):
    """While a command is out (the robot not at rest) the tare waits."""
    h, q, _ = tare_case(lwr, push=0.0, n=600)
    cmd = np.zeros((600, lwr.nj))
    cmd[:300, 0] = 0.1
    q[:, 0] += np.cumsum(np.r_[0, cmd[:-1, 0]]) * TS
    out = sensor_run(sp, lwr, h, q, cmd)
    assert np.all(out.tare[1:300] == TARE["waiting"])
    assert 495 <= np.flatnonzero(out.tare == TARE["done"])[0] <= 505


def test_no_retare_while_a_force_is_applied(lwr, sp):
    """After a robot restart the re-tare accepts no applied force: a 5 N pull (below
    the first tare's bound) is refused as a force; released, the bias is kept."""
    h, q, bias = tare_case(lwr, push=0.0, n=400)
    out = sensor_run(sp, lwr, h, q)
    assert out.tare[-1] == TARE["done"]
    import jax
    import jax.numpy as jnp

    first = jax.jit(lambda s, q, h: sensing.sense(sp, s, lwr.qdot_max, q, h, jnp.zeros(7), TS, TS))
    s = sensing.initial_state(lwr.nj, DTYPE)._replace(q_prev=q[0], q_last=q[0])
    for k in range(400):
        s, m = first(s, jnp.asarray(q[k], DTYPE), jnp.asarray(h[k], DTYPE))
    s = sensing.restarted(s)
    h2, _, _ = tare_case(lwr, push=5.0, n=900, release=500, seed=3)
    statuses = []
    for k in range(900):
        s, m = first(s, jnp.asarray(q[0], DTYPE), jnp.asarray(h2[k], DTYPE))
        statuses.append(int(m.tare))
    statuses = np.array(statuses)
    assert np.any(statuses[:500] == TARE["refused_force"]) and np.all(statuses[:500] != 0)
    assert statuses[-1] == TARE["done"]
    np.testing.assert_allclose(s.h_bias, bias, atol=0.05)


def test_filter_and_deadband(lwr):
    """After the tare a step is low-passed at the cutoff's time constant, less the 1 N
    deadband, along its own direction; a push inside both deadbands is no push."""
    sp = safety.SafetyParams.create(DTYPE, lwr, wrench_cutoff=10.0, tare_time=0.1)
    n, bias = 400, np.array([3.0, -2.0, 5.0, 0.1, 0.2, -0.1])
    h = np.tile(bias, (n, 1))
    h[200:, 2] += np.minimum(np.arange(n - 200) * 4.0, 20)  # 20 N within 5 ms
    h[:, :3] += np.random.default_rng(0).normal(0, 1e-4, (n, 3))  # a real sensor is never still
    q = np.tile(np.asarray(lwr.q_home, float), (n, 1))
    out = sensor_run(sp, lwr, h, q)
    assert np.flatnonzero(out.tare == 0)[0] < 200 and not out.faults.any()
    alpha = 1 - np.exp(-2 * np.pi * 10 * TS)
    filt = np.zeros(n)
    for k in range(200, n):
        filt[k] = filt[k - 1] + alpha * (h[k, 2] - bias[2] - filt[k - 1])
    np.testing.assert_allclose(out.h_ext[:, 2], np.maximum(filt - 1.0, 0), atol=1e-4)
    assert np.all(np.abs(out.h_ext[:, [0, 1, 3, 4, 5]]) < 1e-4) and out.h_ext[-1, 2] > 18.9


@pytest.mark.parametrize(
    "kind, within",
    [
        ("spike", 0),  # 1e100 N in one sample: beyond the rated range
        ("saturate", 0),  # the force at the sensor's range
        ("wrench_jump", 0),  # 60 N in one sample: faster than physics
        ("q_jump", 0),  # 1 rad in one sample
        ("nonfinite", 0),
        ("q_stuck", 30),  # 0.4 rad/s commanded, q frozen: 10 mrad in 25 ms
        ("not_following", 200),  # moving at 30 % of the command
        ("wrench_stuck", 110),  # the same wrench for 0.1 s
    ],
)
def test_implausible_measurements_are_faults(lwr, sp, kind, within):
    ticks, out = sensor_detects(lwr, sp, kind)
    assert ticks.size and 250 <= ticks[0] <= 250 + within, ticks[:5]
    if kind in ("spike", "wrench_jump"):  # the filter did not take the sample in
        assert np.all(np.abs(out.h_ext[250]) < 1e-9) and np.all(np.abs(out.h_ext[251]) < 1e-9)
    if kind in ("q_jump",):  # the joints for the step: the estimate, not the jump
        np.testing.assert_allclose(out.q[250], lwr.q_home, atol=1e-5)


def test_a_real_signal_raises_no_fault(lwr, sp):
    """Noise, a joint moving as commanded, a hand pressing 40 N within 50 ms: nothing."""
    ticks, out = sensor_detects(lwr, sp, "moving")
    h, q, _ = tare_case(lwr, push=40.0, n=600, release=600, ramp=False)
    h[:, 0] = h[:, 0] - 40 + 40 * np.clip((np.arange(600) - 300) / 50, 0, 1)
    push = sensor_run(sp, lwr, h, q)
    assert ticks.size == 0 and not push.faults.any(), (ticks[:5], np.flatnonzero(push.faults)[:5])
