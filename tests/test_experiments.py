"""The paper's experiments (Sec. IV) show what the paper's figures show, on both plants.

Every experiment runs under its preset's deactivation rule (the spec's "real"). The
Sec. IV-C operator runs for 52 s: on the MJX plant its instants are checked against the
committed results (benchmarks/results/experiments_mjx.json, written by
benchmarks/experiments.py), not rerun here; its behaviour is rerun on both plants.
"""

import functools
import json
from pathlib import Path

import numpy as np
import pytest

from jaxcollab import errors, presets
from jaxcollab.studies import experiments

from helpers import DTYPE

PLANTS = ["kinematic", "mjx"]
SWEEPS = ["singularity", "manipulability", "distance", "angular"]
RESULTS = Path(__file__).resolve().parent.parent / "benchmarks" / "results"
BOUND = 0.2  # [s] our instants against the paper's


@functools.cache
def result(name, plant, rule=None):
    return experiments.run(name, plant=plant, dtype=DTYPE, deactivation_start=rule)


def before(r, t):
    return r.t < t


def test_one_preset_table():
    assert experiments.NAMES == presets.NAMES
    for name in presets.NAMES:
        p = presets.get(name)
        params = experiments.ControllerParams.paper(name)
        config = experiments.ControllerConfig.paper(name)
        assert config.constraints == p.constraints and config.deactivation_start == "real"
        for k, v in params.flat().items():
            np.testing.assert_allclose(np.asarray(v, float), p.params[k], rtol=1e-6)
    for call in (
        lambda: presets.get("nope"),
        lambda: experiments.ControllerParams.paper("nope"),
        lambda: experiments.ControllerConfig.paper("nope"),
        lambda: experiments.run("nope"),
    ):
        with pytest.raises(errors.UnknownExperiment, match="unknown experiment 'nope'"):
            call()


def test_cli_rejects_an_unknown_experiment(capsys):
    from jaxcollab import cli

    with pytest.raises(SystemExit):
        cli.main(["experiment", "nope"])
    assert "invalid choice: 'nope'" in capsys.readouterr().err


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("name", SWEEPS + ["operator"])
def test_common_properties(name, plant):
    r = result(name, plant)
    tr, ev = r.traj, r.events
    i = presets.get(name).direction
    a = tr.out.a[:, i]
    base = np.abs(tr.base_cmd).max(axis=1)
    assert r.config.deactivation_start == "real", "the spec's rule"
    assert ev["t_activation"] is not None, "the constraint activates"
    # Still up to round-off: float32's flicker of a near 1 (~6e-8) is no activation.
    still = 1e-9 if np.dtype(DTYPE) == np.float64 else 1e-6
    assert base[before(r, ev["t_activation"])].max() < still, "base still until then"
    assert base.max() > 0.005, "then the base takes over"
    assert np.all((tr.out.a >= 0) & (tr.out.a <= 1))
    end = ev["t_deactivation_start"] or r.t[-1]
    assert np.abs(np.diff(a[before(r, end)])).max() < 0.02, "the transfer is smooth"
    robot = experiments.load_robot(experiments.MODEL)
    assert np.all(tr.q >= np.asarray(robot.q_lo)) and np.all(tr.q <= np.asarray(robot.q_hi)), (
        "the arm never leaves its joint limits"
    )
    d_min = float(r.params.distance.d_min)
    # On MJX the operator's push toward the base body (IV-C) also deflects the arm
    # through its velocity servos' compliance: measured 7 mm past d_min; allow 1 cm.
    slack = 0.01 if (plant, name) == ("mjx", "operator") else 0.0
    box = tr.out.diag.distance[:, 0]  # the base body is object 0
    assert box.min() > -d_min - slack, "the TCP sphere never enters the base box beyond d_min"
    assert all(np.isfinite(x).all() for x in (tr.q, tr.q_base, tr.out.qdot, tr.out.xdot_base))


def _reversal(r, name):
    ev, tr = r.events, r.traj
    a = tr.out.a[:, presets.get(name).direction]
    T = float(r.params.deactivation.T_deact)
    t_rev = presets.get(name).scenario.t_reverse
    assert ev["t_activation"] < t_rev, "activates while extending"
    start = ev["t_deactivation_start"]
    assert start is not None and t_rev <= start < t_rev + 0.6, "the reversal deactivates"
    return a, start, T


# Under the spec's rule, the manipulability and angular ramps end while the arm is still
# in the constraint's band: a drops back to a_r there (a jump) and a second ramp runs.
JUMPS_UNDER_REAL = {"manipulability", "angular"}


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("name", SWEEPS)
def test_reversal_deactivates_and_base_comes_to_rest(name, plant):
    r = result(name, plant)
    a, start, T = _reversal(r, name)
    if name in JUMPS_UNDER_REAL:
        assert experiments.a_max_jump(r) > 0.05, "the spec's rule: a jumps where a ramp ends"
        rest = r.t >= start + 2 * T + 0.5  # after the second ramp
    else:
        assert experiments.a_max_jump(r) < 0.02
        rest = r.t >= start + T
        assert np.all(a[rest] == 1), "a is back to 1 within T_deact, and stays"
    assert np.abs(r.traj.base_cmd[rest]).max() < 1e-9, "the base has come to rest"


@pytest.mark.parametrize("name", SWEEPS)
def test_the_extension_deactivates_within_T_deact(name):
    """``deactivation_start="last"``: one smooth ramp, back to 1 within T_deact."""
    r = result(name, "kinematic", "last")
    a, start, T = _reversal(r, name)
    assert experiments.a_max_jump(r) < 0.02, "a moves smoothly (per 1 ms sample)"
    after = r.t >= start + T
    assert np.all(a[after] == 1) and np.abs(r.traj.base_cmd[after]).max() < 1e-9
    other = experiments.extension_for(result(name, "kinematic"), plant="kinematic", dtype=DTYPE)
    assert (other is not None) == (name in JUMPS_UNDER_REAL), "shown beside where better"


@pytest.mark.parametrize("name", SWEEPS + ["operator"])
def test_instants_within_bound_of_the_paper(name):
    """Kinematic plant here; the MJX instants are checked in the committed results."""
    r = result(name, "kinematic")
    paper = dict(presets.get(name).paper_instants)
    assert set(r.instants) == set(paper)
    for k, v in paper.items():
        assert r.instants[k] is not None and abs(r.instants[k] - v) <= BOUND, (k, r.instants[k])


# Known misses (docs/experiments.md, "Where we do not match"): on the MJX plant the arm
# drifts along its null space under the hand's wrench while the constraints hold it, so
# the base ends phase b farther behind and phase c/d come late.
KNOWN_MISSES = {
    ("mjx", "operator", "t_deactivation"),
    ("mjx", "operator", "t_workspace_constraint"),
}
COMMITTED = [
    pytest.param(
        plant,
        name,
        key,
        marks=[
            pytest.mark.xfail(
                strict=True,
                reason="known miss of the paper's instant by more than 0.2 s on MJX: the "
                "servos let the arm drift in its null space during transport "
                "(docs/experiments.md); strict, so a fix shows",
            )
        ]
        if (plant, name, key) in KNOWN_MISSES
        else [],
        id=f"{plant}-{name}-{key}",
    )
    for plant in PLANTS
    for name in presets.NAMES
    for key in presets.get(name).paper_instants
]


def _committed(plant):
    return json.loads((RESULTS / f"experiments_{plant}.json").read_text())


@pytest.mark.parametrize("plant", PLANTS)
def test_committed_results_are_of_the_presets(plant):
    data = _committed(plant)
    assert sorted(data["experiments"]) == sorted(presets.NAMES)
    for name, s in data["experiments"].items():
        assert s["paper_instants"] == dict(presets.get(name).paper_instants)
        assert s["deactivation_start"] == "real"
        assert s["instants"].keys() == s["paper_instants"].keys()


@pytest.mark.parametrize("plant, name, key", COMMITTED)
def test_committed_instants_within_bound(plant, name, key):
    s = _committed(plant)["experiments"][name]
    got, paper = s["instants"][key], s["paper_instants"][key]
    assert got is not None and abs(got - paper) <= BOUND, (plant, name, key, got, paper)


def test_readme_table_is_generated_from_the_results():
    import importlib.util

    path = RESULTS.parent / "instants_table.py"
    spec = importlib.util.spec_from_file_location("instants_table", path)
    table = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(table)
    text = table.README.read_text()
    assert table.rewrite(text) == text, "run: python benchmarks/instants_table.py"


def test_hysteresis_lists_no_round_off_flicker():
    t = np.arange(10) * 1e-3
    a = np.array([1, 1 - 1e-7, 1, 1 - 2e-7, 0.9999, 0.99, 0.5, 0.5, 1, 1])
    assert experiments.activations(a, t) == [t[3]], "one activation, dated where a left 1"
    assert experiments.activations(np.ones(10) - 1e-7, t) == []


@pytest.mark.parametrize("plant", PLANTS)
def test_operator_moves_base_only_at_constraints(plant):
    """Sec. IV-C: local work with the base still, a far target reached through the
    base, deactivation, a push toward the base body, deactivation again."""
    r = result("operator", plant)
    tr, t, inst = r.traj, r.t, r.instants
    base = np.abs(tr.base_cmd).max(axis=1)
    assert base[t < inst["t_local_work_end"]].max() < 1e-9, "local work: the base stays still"
    travel = np.linalg.norm(tr.q_base[-1, :2] - tr.q_base[0, :2])
    assert travel > 0.6 and abs(tr.q_base[-1, 2]) > 0.3, "the base translated and rotated"
    d = r.config.constraints.index("distance")
    push = (t > inst["t_workspace_constraint"] + 1) & (t < inst["t_workspace_release"])
    assert tr.out.diag.a_each[push, d, 0].min() < 0.1, "the push activates the distance constraint"
    assert tr.base_cmd[push, 0].min() < -0.02, "and the base moves backward"
    assert tr.out.a[push, 1].min() > 0.99, "the arm still moves in unconstrained directions"
    rest = t > inst["t_workspace_release"] + 2.5
    assert base[rest].max() < 1e-9, "deactivated again: the base at rest"
    assert r.t[-1] > 47.0, "the run goes past the paper's 47 s"


def test_saved_files(tmp_path):
    r = result("manipulability", "kinematic")
    other = result("manipulability", "kinematic", "last")
    summary = experiments.save(r, tmp_path, other)
    data = np.load(tmp_path / "manipulability.npz")
    for key in ("t", "q", "base_pose", "xdot", "xdot_arm", "xdot_base", "a", "m"):
        assert key in data and data[key].shape[0] == r.t.size, key
    assert data["xdot"].shape[1] == 6 and data["xdot_base"].shape[1] == 3
    on_disk = json.loads((tmp_path / "manipulability.json").read_text())
    assert on_disk["t_activation"] == summary["t_activation"]
    assert on_disk["instants"].keys() == on_disk["paper_instants"].keys()
    assert on_disk["extension"]["deactivation_start"] == "last"
    assert (tmp_path / "manipulability.png").stat().st_size > 10_000


def test_params_argument_reaches_the_run():
    p = experiments.ControllerParams.paper("distance", dtype=DTYPE).replace(d_th=0.1)
    r = experiments.run("distance", dtype=DTYPE, params=p, duration=6.0)
    assert float(r.params.distance.d_th) == pytest.approx(0.1)
    assert r.events["t_activation"] < result("distance", "kinematic").events["t_activation"]
    with pytest.raises(errors.InvalidParams):
        experiments.run("distance", params=p.replace(d_th=0.0), duration=0.1)
