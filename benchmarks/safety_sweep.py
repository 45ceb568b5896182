"""Random operators and random faults through the hardware path: does anything get past
the safety layer?

Runs ``--operators`` random hand operators (``jaxcollab.sim.operators.random_scenario``:
six targets up to 1.5 m away) for ``--seconds`` each through ``jaxcollab.hardware.step``
(the paper's controller inside the safety layer, with every bound on: joint limits, the
object bound, velocity and acceleration limits, the speed caps at the TCP and at the
points; the tare, the plausibility checks, the latched stop with its manual reset) on
the kinematic plant, each with ``--events`` faults of every kind at random times
(``jaxcollab.sim.faults.KINDS``: the link's, the sensor's, the robot's, a stall of the
loop past the robot's command timeout, a robot restart, a 20 N hand during the tare).
Counts, on every command sent: velocity, acceleration, speed-cap, joint-limit and
d_min violations, non-finite commands; and what happened (ticks moving, latched, resumes
accepted, checks firing with no fault near: false alarms).

Chunked (``--chunk`` operators vmapped, chunk ``i`` from seed ``i``), resumable (each
chunk's counts go to ``--json`` as it ends; a rerun with the same settings skips the
chunks there) and niced (``--nice``). CI runs a small share
(tests/test_hardware.py::test_random_operators_with_random_faults).

    python benchmarks/safety_sweep.py --json benchmarks/results/safety_sweep.json
"""

import argparse
import hashlib
import json
import os
import platform
import sys
import time
from pathlib import Path

VIOLATIONS = ("velocity", "acceleration", "speed", "position", "d_min", "nonfinite")
ROOT = Path(__file__).resolve().parent.parent


def code_hash(model_file):
    """Of what a chunk's counts depend on: the sources of the ``jaxcollab`` modules this
    process imported and the robot's model file. A rerun resumes only the same code;
    edits to modules the sweep never imports keep the finished chunks."""
    files = {
        Path(m.__file__).resolve()
        for name, m in list(sys.modules.items())
        if name.split(".")[0] == "jaxcollab" and getattr(m, "__file__", None)
    }
    digest = hashlib.sha256()
    for f in sorted(files) + [Path(model_file).resolve()]:
        digest.update(os.path.relpath(f, ROOT).encode() + b"\0" + f.read_bytes())
    return digest.hexdigest()[:16]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--operators", type=int, default=1000)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--chunk", type=int, default=50, help="operators per vmapped batch")
    ap.add_argument("--events", type=int, default=12, help="faults per operator")
    ap.add_argument("--nice", type=int, default=5, help="added to this process's niceness")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    os.nice(args.nice)

    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxcollab as jc
    from jaxcollab import models, safety
    from jaxcollab.sim import faults

    robot = jc.load_robot("mobile_lwr4")
    params = jc.ControllerParams.paper("operator")
    config = jc.ControllerConfig.paper("operator", axis_distance="ray", object_limits=True)
    sp = safety.SafetyParams.create(float, robot)
    settings = {
        "operators": args.operators,
        "seconds": args.seconds,
        "chunk": args.chunk,
        "events": args.events,
        "plant": "kinematic",
        "dtype": "float64",
        "config": "ControllerConfig.paper('operator', axis_distance='ray', object_limits=True)",
        "safety": "SafetyParams.create(float, robot): the defaults of docs/safety.md",
        "kinds": list(faults.KINDS),
        "code": code_hash(models.path("mobile_lwr4")),
    }
    old = json.loads(args.json.read_text()) if args.json and args.json.exists() else {}
    result = {
        "settings": settings,
        "chunks": old.get("chunks", {}) if old.get("settings") == settings else {},
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, jax {jax.__version__}",
        "mjx": "not run: MJX compiling under vmap did not finish in 17 min on this shared "
        "2-core CPU in the last round (docs/safety.md); the kinematic plant only",
    }

    def write():
        chunks = result["chunks"].values()
        total = {k: sum(c[k] for c in chunks) for k in faults.Counts._fields if k not in (
            "worst_acceleration", "worst_speed", "closest")}  # fmt: skip
        if chunks:
            total["worst_acceleration"] = max(c["worst_acceleration"] for c in chunks)
            total["worst_speed"] = max(c["worst_speed"] for c in chunks)
            total["closest"] = min(c["closest"] for c in chunks)
        done = sum(c["operators"] for c in chunks)
        result["kinematic"] = {
            "operators": done,
            "samples": int(done * round(args.seconds * 1e3)),
            "violations": {k: total.get(k, 0) for k in VIOLATIONS},
            **{k: v for k, v in total.items() if k not in VIOLATIONS},
            "runtime_s": sum(c["runtime_s"] for c in chunks),
        }
        print(json.dumps(result["kinematic"]), flush=True)
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(result, indent=2) + "\n")

    for i, start in enumerate(range(0, args.operators, args.chunk)):
        if str(i) in result["chunks"]:
            continue
        n = min(args.chunk, args.operators - start)
        began, load = time.perf_counter(), os.getloadavg()
        got = faults.sweep(robot, params, config, sp, n, args.seconds, seed=i, events=args.events)
        got |= {"operators": n, "runtime_s": time.perf_counter() - began}
        got |= {"loadavg_before": load, "loadavg_after": os.getloadavg()}
        result["chunks"][str(i)] = got
        write()
    write()


if __name__ == "__main__":
    main()
