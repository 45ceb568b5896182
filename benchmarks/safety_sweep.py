"""Random operators in batch: does anything get past the safety layer's joint limits?

Runs ``--operators`` random hand operators (``jaxcollab.sim.operators.random_scenario``:
six targets up to 1.5 m away, each pulled toward for a while) for ``--seconds`` each
on the kinematic plant, in chunks of ``--chunk`` (vmapped), then a shorter set on the
MJX plant; counts joint-limit violations, non-finite commands, and samples where the
TCP sphere came closer to an object than d_min (less round-off). Writes the counts as
they come, so a run cut short still reports the size it ran. CI runs 64 x 10 s of the
same (tests/test_safety.py::test_random_operators_in_batch).

    python benchmarks/safety_sweep.py --json benchmarks/results/safety_sweep.json
"""

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--operators", type=int, default=1000)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--chunk", type=int, default=100, help="operators per vmapped batch")
    ap.add_argument("--mjx-operators", type=int, default=16)
    ap.add_argument("--mjx-seconds", type=float, default=5.0)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()

    import jax

    jax.config.update("jax_enable_x64", True)
    import mujoco
    from test_safety import random_operator_counts

    import jaxcollab as jc
    from jaxcollab import models
    from jaxcollab.sim.plants import MjxPlant

    robot = jc.load_robot("mobile_lwr4")
    keys = ("joint_limit_violations", "nonfinite_commands", "closer_than_d_min")
    result = {
        "kinematic": {"operators": 0, "seconds": args.seconds, "samples": 0}
        | dict.fromkeys(keys, 0),
        "dtype": "float64",
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, jax {jax.__version__}",
        "loadavg_before": os.getloadavg(),
    }
    began = time.perf_counter()

    def write():
        result["runtime_s"] = time.perf_counter() - began
        result["loadavg_now"] = os.getloadavg()
        print(json.dumps(result), flush=True)
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(result, indent=2) + "\n")

    kin = result["kinematic"]
    for seed, start in enumerate(range(0, args.operators, args.chunk)):
        n = min(args.chunk, args.operators - start)
        got = random_operator_counts(robot, n, args.seconds, seed=seed)
        for k in (*keys, "operators", "samples"):
            kin[k] += got[k]
        write()
    if args.mjx_operators > 0:
        model = mujoco.MjModel.from_xml_path(str(models.path("mobile_lwr4")))
        plant = MjxPlant(model, robot)
        got = random_operator_counts(
            robot, args.mjx_operators, args.mjx_seconds, seed=10_000, plant=plant
        )
        result["mjx"] = got
        write()


if __name__ == "__main__":
    main()
