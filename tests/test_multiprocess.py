"""``jaxcollab sweep`` and ``jaxcollab tune`` as a user runs them: here, in one process
on one device, with every file and figure they must write; and on JAX's multi-process
runtime, two processes on localhost (``jax.distributed``, a coordinator on 127.0.0.1,
gloo collectives on CPU) of two CPU devices each. Over those four devices the sweep's
points are split (its results this process's, bitwise when optimized, to 1e-10
under the float64 pass's unoptimized code: every call has one shape per device) and so are the tuner's scenarios (its results this process's to round-off: the
reductions' order differs). The two processes start with JAX's float64 off: for the
float64 pass's study the CLI turns it on (``study_file.use_dtype``), or they fail."""

import json
import os
import socket
import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest

import jaxcollab as jc
from jaxcollab import cli
from jaxcollab.studies import sweep

from helpers import CLI_STUDY, DTYPE, X64

TIMEOUT = 600  # [s] per process: generous, the CI machine may be busy


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(**extra):
    # JAX's variables are the test's to set, all but the run's compilation cache
    # (tests/conftest.py): process 0 writes it and reads it back (process 1's keys are
    # its own and it writes none), its tune its sweep's program, a warm cache all of them.
    keep = {"JAX_COMPILATION_CACHE_DIR"}
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_") or k in keep}
    env |= {
        "JAX_PLATFORMS": "cpu",
        # JAX's float64 off: for a float64 study the CLI turns it on (study_file.use_dtype).
        "JAX_ENABLE_X64": "0",
        # The user's flags (an ISA cap, say) as here, so that the sweeps compare alike.
        "XLA_FLAGS": f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count=2",
        "JAX_LOG_COMPILES": "1",  # the tuning step must compile once (counted below)
    }
    return env | extra


def _both(study, out, env, extra=()):
    """``jaxcollab sweep`` then ``jaxcollab tune`` in one shell, as a user would."""
    cmd = " && ".join(
        subprocess.list2cmdline(
            [sys.executable, "-m", "jaxcollab.cli", c, str(study), "--out", f"{out}_{c}", *extra]
        )
        for c in ("sweep", "tune")
    )
    return subprocess.Popen(
        cmd, shell=True, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )


def _wait(procs):
    logs = []
    for p in procs:
        try:
            out, _ = p.communicate(timeout=TIMEOUT)
        except subprocess.TimeoutExpired:
            for q in procs:
                q.kill()
            pytest.fail("a process did not finish in time")
        logs.append(out)
        assert p.returncode == 0, out[-4000:]
    return logs


def _results(sweep_out, tune_out):
    s = np.load(sweep_out.with_suffix(".npz"))
    t = np.load(tune_out.with_name(tune_out.name + ".history.npz"))
    params = json.loads(tune_out.with_name(tune_out.name + ".params.json").read_text())
    return {
        **{f"sweep/{k}": s[k] for k in s.files},
        **{f"tune/{k}": t[k] for k in t.files},
        **{f"params/{k}": np.asarray(params["params"][k]) for k in ("m_th", "d_th")},
    }


@pytest.mark.once  # dtype-independent plumbing: the float64 pass runs it
def test_cli_sweep_and_tune_here_and_on_two_processes(tmp_path, capsys):
    study = tmp_path / "study.toml"
    # The flatness report's scans: the sweep grid's ends, four points, which on the four
    # devices there is one call of one point per device: the sweep's own program, which
    # process 0's tune then reads from the compilation cache (compiled once, not twice).
    scan = "[tune.scan]\nm_th = [0.05, 0.1]\nd_th = [0.15, 0.3]\n"
    study.write_text(CLI_STUDY.format(dtype=jnp.dtype(DTYPE).name) + scan)
    # Two processes, started first, run meanwhile: process 0 by flags, process 1 by
    # JAX's environment variables (both ways work). Their study skips the held-out
    # evaluation, which the comparison does not read (CPU time the CI shares).
    pair = tmp_path / "pair.toml"
    pair.write_text(study.read_text().replace("held_out = 2", "held_out = 0"))
    assert pair.read_text() != study.read_text()
    port = _free_port()
    flags = ["--coordinator", f"127.0.0.1:{port}", "--num-processes", "2", "--process-id", "0"]
    procs = [
        _both(pair, tmp_path / "multi", _env(), flags),
        _both(
            pair,
            tmp_path / "multi1",
            _env(
                JAX_COORDINATOR_ADDRESS=f"127.0.0.1:{port}",
                JAX_NUM_PROCESSES="2",
                JAX_PROCESS_ID="1",
            ),
        ),
    ]
    try:
        _here(study, tmp_path, capsys)
    finally:
        logs = _wait(procs)
    assert "tune: best loss" in logs[0] and "tune: best loss" in logs[1]
    # Once for both steps: the multipliers come back sharded as they went in (they went
    # in replicated and came back split over the scenarios: a second compilation).
    assert [log.count("Finished XLA compilation of jit(tuning_step)") for log in logs] == [1, 1]
    here = _results(tmp_path / "sw", tmp_path / "tu")
    multi = _results(tmp_path / "multi_sweep", tmp_path / "multi_tune")
    assert set(multi) == set(here)
    for k in multi:
        assert np.all(np.isfinite(here[k])), k  # (NaN would compare equal to NaN)
        if k.startswith("sweep/"):  # each point on one device, in calls of one shape
            # Bitwise when optimized; this pass's unoptimized code (docs/testing.md)
            # compiles the hand's twist (a jvp) apart in the sharded program: 1e-12 in the
            # 1 kHz jerks, 2e-13 elsewhere.
            np.testing.assert_allclose(multi[k], here[k], rtol=1e-10, atol=0, err_msg=k)
        else:  # the scenarios on one device here, four there: the sums' order differs
            np.testing.assert_allclose(multi[k], here[k], rtol=1e-9 if X64 else 1e-4, err_msg=k)
    summary = lambda out: json.loads((tmp_path / f"{out}.summary.json").read_text())
    assert (summary("tu")["devices"], summary("multi_tune")["devices"]) == (1, 4)
    # Scenarios per device per pass: the four split over the four devices there.
    assert (summary("tu")["chunk"], summary("multi_tune")["chunk"]) == (4, 1)
    assert not (tmp_path / "multi1_sweep.npz").exists()  # only process 0 writes
    assert np.ptp(multi["sweep/metric/loss"]) > 0 and multi["tune/loss"].shape == (2, 1)


def _here(study, tmp_path, capsys):
    """The sweep and the tune in this process, and everything they write."""
    assert cli.main(["sweep", str(study), "--out", str(tmp_path / "sw")]) == 0
    points, results, meta = sweep.load(tmp_path / "sw")
    assert results["loss"].shape == (6,) and meta["rollouts"] == 24
    assert set(meta["flatness"]["params"]) == {"m_th", "d_th"}
    assert meta["feasible_points"] == int(np.sum(results["violation"] <= 0))
    assert (tmp_path / "sw_loss.png").exists() and (tmp_path / "sw_violation.png").exists()
    assert cli.main(["tune", str(study), "--out", str(tmp_path / "tu")]) == 0
    tuned = jc.ControllerParams.load(tmp_path / "tu.params.json")
    doc = json.loads((tmp_path / "tu.params.json").read_text())
    assert doc["rules"] == {  # the rules it was tuned under (the robot's, but the ray)
        "constraints": ["manipulability", "distance"],
        "merge": "product",
        "axis_distance": "ray",
        "deactivation": True,
        "deactivation_start": "real",
        "deactivation_confirm": 0.05,
        "object_limits": False,
    }
    summary = json.loads((tmp_path / "tu.summary.json").read_text())
    ev = summary["evaluation"]
    assert set(ev) == {"training", "held_out"} and summary["scenarios"]["held_out"] == 2
    # The tuner's loss and the evaluation's come from two programs (the tuning step, a
    # plain evaluation): float32 round-off, carried through the closed loop, shows
    # (seen: 1.4e-3 relative).
    assert summary["best_loss"] == pytest.approx(
        ev["training"]["study"]["tuned"]["loss"], rel=1e-5 if X64 else 5e-3
    )
    tuned_train = ev["training"]["study"]["tuned"]
    assert sum(tuned_train["terms"].values()) == pytest.approx(tuned_train["loss"], rel=1e-5)
    assert tuned_train["feasible"] == summary["best_feasible"]
    assert set(tuned_train["constraints"]) == {"base_travel_local", "distance_min"}
    assert ev["held_out"]["paper_rules"]["paper"]["loss"] > 0
    assert set(summary["flatness"]["params"]) == {"m_th", "d_th"}
    assert float(tuned.manipulability.m_th) == pytest.approx(
        summary["best_params"]["m_th"], rel=1e-6
    )
    assert (tmp_path / "tu.history.npz").exists() and (tmp_path / "tu.png").exists()
    assert "tune: best loss" in capsys.readouterr().out
