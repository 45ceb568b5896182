"""What the benchmark scripts share: the device's name, the machine line, timers, a
results file rewritten after every record, and the GPU preflight.

Import it after ``jaxcollab`` (which sets the CPU XLA flag before jax is imported).
"""

import json
import os
import platform
import time
from pathlib import Path

import jax
import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"


def device_name(device=None):
    """``platform:kind`` of ``device`` (default: JAX's first), e.g. ``gpu:NVIDIA H100
    80GB HBM3``; the ``device`` field of every record."""
    d = device or jax.devices()[0]
    return f"{d.platform}:{d.device_kind}"


def is_gpu(record_or_device):
    """Whether a record (its ``device``) or a device name is a GPU's."""
    name = (
        record_or_device.get("device", "")
        if isinstance(record_or_device, dict)
        else record_or_device
    )
    return str(name).startswith(("gpu", "cuda"))


def cpu_model():
    """The CPU's model name (``/proc/cpuinfo``), else the architecture: timings on two
    x86 machines differ by several times."""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.machine()


def machine():
    """One line: CPU, cores, JAX's devices and version, load average."""
    load = "/".join(f"{x:.1f}" for x in os.getloadavg())
    return (
        f"{cpu_model()}, {os.cpu_count()} cores, {jax.device_count()} "
        f"{jax.default_backend()} device(s), jax {jax.__version__}, load {load} (1/5/15 min)"
    )


def time_call(run, args=()):
    """``(seconds, compile_seconds)``: a first call (compilation included), then the
    wall time of a second one, each until the result is ready."""
    t0 = time.perf_counter()
    jax.block_until_ready(run(*args))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(run(*args))
    return time.perf_counter() - t0, compile_s


def median_time(run, calls):
    """Median wall time [s] of ``calls`` warm calls of ``run()``."""
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        jax.block_until_ready(run())
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def write_json(path, data):
    """Write ``data`` to ``path`` whole or not at all (a temporary file, renamed)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


class Results:
    """A results file rewritten after every change: a run cut short (a time limit, a
    crash, an out-of-memory batch) keeps every record it made.

    ``Results(path, **fields)`` starts ``{"device", "machine", **fields, "records":
    [], "complete": False}``; :meth:`add` appends a record, :meth:`set` sets fields,
    :meth:`done` marks it complete. ``path=None`` keeps it in memory only.
    """

    def __init__(self, path, **fields):
        self.path = None if path is None else Path(path)
        self.data = {"device": device_name(), "machine": machine(), **fields}
        self.data.update(records=[], complete=False)
        self._write()

    def add(self, record):
        self.data["records"].append(record)
        self._write()
        return record

    def set(self, **fields):
        self.data.update(fields)
        self._write()

    def done(self, **fields):
        self.set(**fields, complete=True, machine=machine())

    def _write(self):
        if self.path is not None:
            write_json(self.path, self.data)


def require_gpu():
    """Stop unless JAX's first device is a GPU (``GPU_SMOKE=1``: the CPU stands in)."""
    if os.environ.get("GPU_SMOKE") == "1":
        return
    d = jax.devices()[0]
    if d.platform != "gpu":
        raise SystemExit(
            f"no GPU: JAX's first device is {d} (JAX_PLATFORMS="
            f"{os.environ.get('JAX_PLATFORMS')!r}); a CPU result must not pass for a GPU's"
        )
