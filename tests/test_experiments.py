"""The paper's experiments (Sec. IV) show what the paper's figures show, on both plants.

Every experiment runs under its preset's deactivation rule (the spec's "real") with the
default Eq. (21) confirmation, once per plant in this session: ``test_experiment``
checks everything one run must show (its figure's properties, the paper's instants
within 0.2 s and, for the Sec. IV-C operator, the paper's events and no others), so
that no xdist worker runs an experiment twice. Nothing here reads benchmarks/results
but the check that the README's table is generated from it.
"""

import functools
import json
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcollab import errors, presets, sim
from jaxcollab.studies import experiments, metrics

from helpers import DTYPE, sphere_distances

PLANTS = ["kinematic", "mjx"]
SWEEPS = ["singularity", "manipulability", "distance", "angular"]
RESULTS = Path(__file__).resolve().parent.parent / "benchmarks" / "results"
BOUND = 0.2  # [s] our instants against the paper's
JUMP = 0.01  # the largest change of the operator's a in one 1 ms sample
# Still up to round-off [m/s, rad/s]: float32's flicker of a near 1 (~6e-8) moves the
# base by ~1e-8 and is no activation.
STILL = 1e-9 if np.dtype(DTYPE) == np.float64 else 1e-6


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
        assert config.names == p.constraints and config.deactivation_start == "real"
        assert set(p.params) <= set(params.flat())  # the preset sets leaves that exist
        for k, v in p.params.items():
            np.testing.assert_allclose(np.asarray(params.flat()[k], float), v, rtol=1e-6)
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
def test_experiment(name, plant):
    """One run of each experiment per plant, and everything it must show."""
    if plant == "mjx" and name != "operator" and np.dtype(DTYPE) != np.float64:
        # The float32 pass runs MJX on IV-C only (the longest run, and the one the
        # tuning evaluates): the sweeps' float32 closed loops run on the kinematic
        # plant, MJX's float32 physics is checked against MuJoCo C in test_sim.py, and
        # each MJX sweep here is 20-30 s on 2 cores.
        pytest.skip("float32 MJX: IV-C only; the float64 pass runs every experiment")
    r = result(name, plant)
    _common_properties(r, name)
    _instants_within_bound(r, name)
    if name == "operator":
        _operator_moves_base_only_at_constraints(r)
        _operator_shows_the_papers_events_only(r)
        _metrics_events_are_the_experiments_events(r)
    else:
        _reversal_deactivates_and_base_comes_to_rest(r, name)


def _common_properties(r, name):
    tr, ev = r.traj, r.events
    i = presets.get(name).direction
    a = tr.out.a[:, i]
    base = np.abs(tr.base_cmd).max(axis=1)
    assert r.config.deactivation_start == "real", "the spec's rule"
    assert ev["t_activation"] is not None, "the constraint activates"
    assert base[before(r, ev["t_activation"])].max() < STILL, "base still until then"
    assert base.max() > 0.005, "then the base takes over"
    assert np.all((tr.out.a >= 0) & (tr.out.a <= 1))
    end = ev["t_deactivation_start"] or r.t[-1]
    assert np.abs(np.diff(a[before(r, end)])).max() < 0.02, "the transfer is smooth"
    robot = experiments.load_robot(experiments.MODEL)
    assert np.all(tr.q >= np.asarray(robot.q_lo)) and np.all(tr.q <= np.asarray(robot.q_hi)), (
        "the arm never leaves its joint limits"
    )
    d_min = float(r.params.distance.d_min)
    radius = r.params.distance.radius  # (the distance constraint may not be in C)
    box = jax.jit(jax.vmap(lambda q, qb: sphere_distances(robot, radius, q, qb)[0]))(
        jnp.asarray(tr.q), jnp.asarray(tr.q_base)
    )  # the base body is object 0
    assert box.min() > -d_min, "the TCP sphere never enters the base box beyond d_min"
    assert all(np.isfinite(x).all() for x in (tr.q, tr.q_base, tr.out.qdot, tr.out.xdot_base))


def _instants_within_bound(r, name):
    paper = dict(presets.get(name).paper_instants)
    assert set(r.instants) == set(paper)
    for k, v in paper.items():
        got = r.instants[k]
        assert got is not None and abs(got - v) <= BOUND, (r.plant, name, k, got, v)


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


def _reversal_deactivates_and_base_comes_to_rest(r, name):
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


def _operator_moves_base_only_at_constraints(r):
    """Sec. IV-C: local work with the base still, a far target reached through the
    base, deactivation, a push toward the base body, deactivation again."""
    tr, t, inst = r.traj, r.t, r.instants
    base = np.abs(tr.base_cmd).max(axis=1)
    assert base[t < inst["t_local_work_end"]].max() < STILL, "local work: the base stays still"
    travel = np.linalg.norm(tr.q_base[-1, :2] - tr.q_base[0, :2])
    assert travel > 0.6 and abs(tr.q_base[-1, 2]) > 0.3, "the base translated and rotated"
    d = r.config.names.index("distance")
    push = (t > inst["t_workspace_constraint"] + 1) & (t < inst["t_workspace_release"])
    assert tr.out.diag.a_each[push, d, 0].min() < 0.1, "the push activates the distance constraint"
    assert tr.base_cmd[push, 0].min() < -0.02, "and the base moves backward"
    assert tr.out.a[push, 1].min() > 0.99, "the arm still moves in unconstrained directions"
    rest = t > inst["t_workspace_release"] + 2.5
    assert base[rest].max() < 1e-9, "deactivated again: the base at rest"
    assert r.t[-1] > 47.0, "the run goes past the paper's 47 s"


def _operator_shows_the_papers_events_only(r):
    """Two activations (12 s, 38 s) and two deactivations (30 s, 47 s), as in Fig. 7; no
    other Eq. (21) ramp starts on vx, vy, wz, and a never jumps."""
    ev, inst = r.events, r.instants
    assert ev["activations"] == [inst["t_local_work_end"], inst["t_workspace_constraint"]]
    assert ev["deactivations"] == [inst["t_deactivation"], inst["t_workspace_release"]]
    ramping = r.traj.out.diag.ramping[:, :, experiments.SPLIT].any(axis=(1, 2))
    starts = np.flatnonzero(np.diff(np.r_[0, ramping.astype(int)]) == 1)
    assert len(starts) <= 2, f"Eq. (21) ramps start at {r.t[starts][:10]} s"
    assert experiments.a_max_jump(r) < JUMP, "a moves smoothly (per 1 ms sample)"


def _metrics_events_are_the_experiments_events(r):
    """``Metrics`` reads the same events off the same trajectory, each at its onset: the
    base's first command for an activation, a ramp's first sample for a deactivation."""
    robot = experiments.load_robot(experiments.MODEL)
    m = metrics.evaluate(robot, r.traj, r.config.ts)
    ev, ts = r.events, r.config.ts
    assert round(float(m.t_activation) / ts) == round(ev["t_activation"] / ts)
    assert float(m.n_activations) == len(ev["activations"]) == 2
    assert float(m.n_deactivations) == len(ev["deactivations"]) == 2
    k = round(ev["t_activation"] / ts)
    cmd = np.abs(r.traj.out.xdot_base).max(axis=1)
    assert cmd[:k].max() < STILL and cmd[k] > 0, "the base's first command"
    ramping = r.traj.out.diag.ramping[:, :, experiments.SPLIT].any(axis=(1, 2))
    for t in ev["deactivations"]:
        k = round(t / ts)
        assert ramping[k] and not ramping[k - 1], f"a ramp starts at {t} s"


def test_readme_table_is_generated_from_the_results():
    import importlib.util

    path = RESULTS.parent / "instants_table.py"
    spec = importlib.util.spec_from_file_location("instants_table", path)
    table = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(table)
    text = table.README.read_text()
    assert table.rewrite(text) == text, "run: python benchmarks/instants_table.py"


def test_saved_files(tmp_path):
    r = result("manipulability", "kinematic")
    other = result("manipulability", "kinematic", "last")
    summary = experiments.save(r, tmp_path, other)
    data = np.load(tmp_path / "manipulability.npz")
    for key in ("t", "q", "base_pose", "xdot", "xdot_arm", "xdot_base", "a", "manipulability/m"):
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


def test_a_plant_object_runs_as_its_name():
    """``run`` takes a plant or its name: the same run, and the summary names it."""
    kw = dict(dtype=DTYPE, duration=0.8)  # the reference starts at 0.5 s
    by_name = experiments.run("singularity", plant="kinematic", **kw)
    by_object = experiments.run("singularity", plant=sim.KinematicPlant(), **kw)
    assert np.ptp(by_object.traj.q, axis=0).max() > 1e-3  # the arm moved [rad]
    np.testing.assert_array_equal(by_object.traj.q, by_name.traj.q)
    np.testing.assert_array_equal(by_object.traj.out.a, by_name.traj.out.a)
    assert experiments.summary(by_object) == experiments.summary(by_name)
    assert experiments.summary(by_object)["plant"] == "kinematic"


def test_each_name_stands_for_its_plant():
    for name, kind in (("kinematic", sim.KinematicPlant), ("mjx", sim.MjxPlant)):
        plant = experiments.make_plant(name)
        assert type(plant) is kind and experiments.plant_name(plant) == name
        assert experiments.make_plant(plant) is plant
    assert list(experiments.PLANTS) == ["kinematic", "mjx"]


@pytest.mark.parametrize(
    "plant, message",
    [
        ("mujoco", "unknown plant 'mujoco'; the names are 'kinematic', 'mjx'"),
        (
            3,
            "plant must be a sim.Plant (an object with init, observe, rates and apply) or a name "
            "('kinematic', 'mjx'), got type int",
        ),
    ],
)
def test_an_unknown_plant_is_refused_by_name(plant, message):
    for call in (experiments.run, experiments.setup):
        with pytest.raises(errors.InvalidConfig, match=re.escape(message)):
            call("singularity", plant=plant)
