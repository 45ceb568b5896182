"""JAX's multi-process runtime: two processes on localhost (``jax.distributed``, a
coordinator on 127.0.0.1, gloo collectives on CPU), two forced CPU devices each, run
``jaxcollab sweep`` and ``jaxcollab tune``; their results equal a single process's
with the same four devices (bitwise, or within 1 ulp). (One device against four differs
by round-off only: tests/test_sweep.py.)"""

import json
import os
import socket
import subprocess
import sys

import numpy as np
import pytest

from helpers import X64

STUDY = """
[problem]
experiment = "manipulability"  # one constraint: a small program, quick to compile
scenarios = 4
duration = 0.12
dtype = "{dtype}"
[problem.params]
m_th = 0.09
[loss]
base_travel_local = 20.0
tracking_rms = 10.0
base_jerk_rms = 2e-4
[sweep]
[sweep.grid]
m_th = [0.06, 0.07, 0.08, 0.09, 0.1]
[tune]
params = ["m_th"]
steps = 2
held_out = 0
operator = false
[tune.starts]
m_th = [0.09, 0.07]
"""
TIMEOUT = 600  # [s] per process: generous, the CI machine may be busy


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(devices, **extra):
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_")}
    env |= {
        "JAX_PLATFORMS": "cpu",
        "JAX_ENABLE_X64": "1" if X64 else "0",
        "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}",
    }
    return env | extra


def _cli(command, study, out, extra=()):
    return [sys.executable, "-m", "jaxcollab.cli", command, str(study), "--out", str(out), *extra]


def _run_both(study, tmp, tag, env, extra=()):
    """``jaxcollab sweep`` then ``jaxcollab tune`` in one shell, as a user would."""
    cmd = " && ".join(
        subprocess.list2cmdline(_cli(c, study, tmp / f"{tag}_{c}", extra))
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


def _results(tmp, tag):
    sweep = np.load(tmp / f"{tag}_sweep.npz")
    tune = np.load(tmp / f"{tag}_tune.history.npz")
    params = json.loads((tmp / f"{tag}_tune.params.json").read_text())
    return {
        **{f"sweep/{k}": sweep[k] for k in sweep.files},
        **{f"tune/{k}": tune[k] for k in tune.files},
        "params": np.asarray(params["params"]["m_th"]),
    }


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    if not X64:
        # Six processes compiling sweeps and tuning steps: run once per CI, in the
        # float64 pass (the runtime path does not depend on the dtype; float32 sweeps
        # and tuning are tested in-process in test_sweep.py and test_tuning.py).
        pytest.skip(
            "multi-process run: float64 pass only (six processes compiling; the float32 "
            "sweep and tuning run in-process in test_sweep.py and test_tuning.py)"
        )
    tmp = tmp_path_factory.mktemp("multiprocess")
    study = tmp / "study.toml"
    study.write_text(STUDY.format(dtype="float64" if X64 else "float32"))
    port = _free_port()
    # Process 0 by flags, process 1 by JAX's environment variables: both ways work.
    flags = ["--coordinator", f"127.0.0.1:{port}", "--num-processes", "2", "--process-id", "0"]
    procs = [
        _run_both(study, tmp, "multi", _env(2), flags),
        _run_both(
            study,
            tmp,
            "multi1",
            _env(
                2,
                JAX_COORDINATOR_ADDRESS=f"127.0.0.1:{port}",
                JAX_NUM_PROCESSES="2",
                JAX_PROCESS_ID="1",
            ),
        ),
    ]
    logs = _wait(procs)
    _wait([_run_both(study, tmp, "single", _env(4))])
    return tmp, logs


def test_two_processes_equal_one_process_on_the_same_devices(runs):
    tmp, logs = runs
    assert "tune: best loss" in logs[0] and "tune: best loss" in logs[1]
    multi, single = _results(tmp, "multi"), _results(tmp, "single")
    assert set(multi) == set(single)
    for k in multi:
        np.testing.assert_array_max_ulp(multi[k], single[k], maxulp=1)
    assert not (tmp / "multi1_sweep.npz").exists()  # only process 0 writes
    assert np.ptp(multi["sweep/metric/loss"]) > 0 and multi["tune/loss"].shape == (2, 2)
