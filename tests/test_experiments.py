"""The paper's experiments (Sec. IV) show what the paper's figures show, on both plants."""

import functools

import numpy as np
import pytest

from jaxcollab.studies import experiments

from helpers import DTYPE

PLANTS = ["kinematic", "mjx"]
SWEEPS = ["singularity", "manipulability", "distance", "angular"]


@functools.cache
def result(name, plant):
    return experiments.run(name, plant=plant, dtype=DTYPE)


def before(r, t):
    return r.t < t


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("name", SWEEPS + ["operator"])
def test_common_properties(name, plant):
    r = result(name, plant)
    tr, ev = r.traj, r.events
    i = experiments.SPECS[name]["direction"]
    a = tr.out.a[:, i]
    base = np.abs(tr.base_cmd).max(axis=1)
    assert ev["t_activation"] is not None, "the constraint activates"
    assert base[before(r, ev["t_activation"])].max() < 1e-9, "base still until then"
    assert base.max() > 0.005, "then the base takes over"
    assert np.all((tr.out.a >= 0) & (tr.out.a <= 1))
    assert np.abs(np.diff(a)).max() < 0.02, "a moves smoothly (per 1 ms sample)"
    robot = experiments.load_robot(experiments.MODEL)
    assert np.all(tr.q >= np.asarray(robot.q_lo)) and np.all(tr.q <= np.asarray(robot.q_hi)), (
        "the arm never leaves its joint limits"
    )
    d_min = float(r.params.distance.d_min)
    box = tr.out.diag.distance[:, 0]  # the base body is object 0
    assert box.min() > -d_min, "the TCP sphere never enters the base box beyond d_min"
    assert all(np.isfinite(x).all() for x in (tr.q, tr.q_base, tr.out.qdot, tr.out.xdot_base))


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("name", SWEEPS)
def test_reversal_deactivates_and_base_comes_to_rest(name, plant):
    r = result(name, plant)
    ev, tr = r.events, r.traj
    i = experiments.SPECS[name]["direction"]
    a = tr.out.a[:, i]
    T = float(r.params.deactivation.T_deact)
    assert ev["t_activation"] < experiments.T_REVERSE, "activates while extending"
    start = ev["t_deactivation_start"]
    assert start is not None and experiments.T_REVERSE <= start < experiments.T_REVERSE + 0.6, (
        "the reversal triggers the deactivation"
    )
    after = r.t >= start + T
    assert np.all(a[after] == 1), "a is back to 1 within T_deact, and stays"
    assert np.abs(tr.base_cmd[after]).max() < 1e-9, "the base has come to rest"


@pytest.mark.parametrize("plant", PLANTS)
def test_operator_moves_base_only_at_constraints(plant):
    """Sec. IV-C: local work with the base still, a far target reached through the
    base, deactivation, a push toward the base body, deactivation again."""
    r = result("operator", plant)
    tr, t = r.traj, r.t
    base = np.abs(tr.base_cmd).max(axis=1)
    assert base[t < 10.0].max() < 1e-9, "local work: the base stays still"
    travel = np.linalg.norm(tr.q_base[-1, :2] - tr.q_base[0, :2])
    assert travel > 0.6 and abs(tr.q_base[-1, 2]) > 0.3, "the base translated and rotated"
    constraints = r.config.constraints
    d = constraints.index("distance")
    push = (t > 31.0) & (t < 36.0)
    assert tr.out.diag.a_each[push, d, 0].min() < 0.1, "the push activates the distance constraint"
    assert tr.base_cmd[push, 0].min() < -0.05, "and the base moves backward"
    assert tr.out.a[push, 1].min() > 0.99, "the arm still moves in unconstrained directions"
    assert base[t > 41.0].max() < 1e-9, "deactivated again: the base at rest"
    assert len(r.events["deactivations"]) >= 2


def test_saved_files(tmp_path):
    import json

    r = result("distance", "kinematic")
    summary = experiments.save(r, tmp_path)
    data = np.load(tmp_path / "distance.npz")
    for key in ("t", "q", "base_pose", "xdot", "xdot_arm", "xdot_base", "a", "dx"):
        assert key in data and data[key].shape[0] == r.t.size, key
    assert data["xdot"].shape[1] == 6 and data["xdot_base"].shape[1] == 3
    on_disk = json.loads((tmp_path / "distance.json").read_text())
    assert on_disk["t_activation"] == summary["t_activation"] and "paper" in on_disk
    assert (tmp_path / "distance.png").stat().st_size > 10_000
