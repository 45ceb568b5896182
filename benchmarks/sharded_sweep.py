"""Sharded sweep throughput: rollouts per second against the number of devices, and
the scaling efficiency (throughput on N devices / (N x throughput on one)).

The sweep of ``tuning/mth_dth.toml`` (its loss, scenarios and horizon, shortened by
``--duration``) with ``chunk`` points per device, so every device count runs the same
per-device program. ``--cpu-devices N`` forces N host devices (XLA's
``--xla_force_host_platform_device_count``) for machines without several GPUs; they
share the CPU's cores, so that figure measures the sharding's overhead, not a speed-up.

    python benchmarks/sharded_sweep.py --json benchmarks/results/sharded_sweep.json
    python benchmarks/sharded_sweep.py --cpu-devices 4 --json benchmarks/results/sharded_sweep.json
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", type=Path, default=ROOT / "tuning" / "mth_dth.toml")
    ap.add_argument("--cpu-devices", type=int, default=0)
    ap.add_argument("--duration", type=float, default=1.0, help="rollout horizon [s]")
    ap.add_argument("--chunk", type=int, default=64, help="points per device per call")
    ap.add_argument("--calls", type=int, default=3, help="timed calls per device count")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    if args.cpu_devices:
        os.environ["JAX_PLATFORMS"] = "cpu"
        os.environ["XLA_FLAGS"] = (
            os.environ.get("XLA_FLAGS", "")
            + f" --xla_force_host_platform_device_count={args.cpu_devices}"
        )
    # isort: off
    import jaxcollab  # noqa: F401  (before jax: the CPU XLA flag)

    # isort: on
    import _common
    import jax
    import numpy as np

    from jaxcollab.studies import study_file, sweep

    cfg = study_file.load(args.config)
    # float32, what a GPU sweeps in (the study itself is float64, the CPU's reference).
    cfg = dict(cfg, problem=dict(cfg["problem"], duration=args.duration, dtype="float32"))
    prob = study_file.problem(cfg)
    evaluate = study_file.evaluator(prob)
    devices = jax.local_devices()
    counts = [n for n in (1, 2, 4, 8, 16) if n <= len(devices)]
    kind = _common.device_name(devices[0])
    if args.cpu_devices:
        kind += f" (forced x{args.cpu_devices} on {os.cpu_count()} cores)"
    rows, reference = [], None
    print(f"{'device':>40} {'devices':>7} {'rollouts/s':>11} {'efficiency':>10}")
    for n in counts:
        points = sweep.sample(0, args.chunk * n * args.calls, m_th=(0.03, 0.1), d_th=(0.02, 0.25))
        sweep.run(
            evaluate, points, chunk=args.chunk, devices=devices[:n], progress=False
        )  # compile
        t0 = time.perf_counter()
        out = sweep.run(evaluate, points, chunk=args.chunk, devices=devices[:n], progress=False)
        seconds = time.perf_counter() - t0
        assert np.all(np.isfinite(out["loss"]))
        rate = len(points["m_th"]) * prob.n_scenarios / seconds
        reference = reference or rate
        eff = rate / (n * reference)
        rows.append(
            {
                "device": kind,
                "devices": n,
                "rollouts_per_s": rate,
                "efficiency": eff,
                "horizon_s": args.duration,
                "chunk_per_device": args.chunk,
                "scenarios": prob.n_scenarios,
            }
        )
        print(f"{kind:>40} {n:7d} {rate:11.1f} {eff:10.1%}", flush=True)
    if args.json:
        old = json.loads(args.json.read_text()) if args.json.exists() else []
        _common.write_json(args.json, [o for o in old if o.get("device") != kind] + rows)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
