"""The GPU against the CPU: the five paper experiments and a sweep of a study, float32.

Runs every experiment (``jaxcollab.studies.experiments.run``) and a ``points``-point
grid of the study's parameters (``jaxcollab.studies.sweep.run``) once on each of two
devices and compares them:

- event instants (``events`` and ``instants`` of each experiment) within 2 samples;
- the merged selection ``a`` (n, 6) of each experiment within 1e-3;
- the study's losses within 1e-3 relative.

Writes ``{"device", "reference", "checks": [{"name", "max_error", "tolerance", "ok"}],
"complete", "ok"}`` (rewritten after every check) and exits 1 when a check fails.

    python benchmarks/gpu_check.py --json benchmarks/results/gpu_check.json
    python benchmarks/gpu_check.py --devices cpu,cpu --duration 0.3 --points 4  # smoke
"""

# isort: off
import jaxcollab as jc  # noqa: F401  (first: it sets the CPU XLA flag before jax is imported)
# isort: on

import argparse
import json
import sys
import time
from pathlib import Path

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxcollab.studies import experiments, study_file, sweep  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
STUDY = ROOT / "tuning" / "mth_dth.toml"
EVENT_SAMPLES = 2  # event instants may differ by this many samples
A_TOL = 1e-3  # max |a_device - a_reference|
LOSS_RTOL = 1e-3  # max |loss_device - loss_reference| / |loss_reference|


def device(spec):
    """``"gpu"``, ``"cpu"``, ``"cuda"``... or ``"cpu:1"`` -> a jax.Device."""
    platform, _, index = spec.partition(":")
    return jax.devices(platform)[int(index or 0)]


def experiment_on(dev, name, duration):
    with jax.default_device(dev):
        r = experiments.run(name, dtype=jnp.float32, duration=duration)
    times = {**r.instants}
    for k, v in r.events.items():
        times[k] = v
    return r.traj.out.a, times, r.config.ts


def time_error(a, b):
    """Largest difference of two event records [s] (inf where one has an event the
    other lacks, or a different number of them)."""
    worst = 0.0
    for k in sorted(set(a) | set(b)):
        x, y = a.get(k), b.get(k)
        xs = x if isinstance(x, list) else [x]
        ys = y if isinstance(y, list) else [y]
        if len(xs) != len(ys):
            return float("inf")
        for u, v in zip(xs, ys):
            if (u is None) != (v is None):
                return float("inf")
            if u is not None:
                worst = max(worst, abs(u - v))
    return worst


def study_on(dev, points_per_axis, scenarios, duration):
    cfg = study_file.load(STUDY)
    settings = []
    if scenarios is not None:
        settings.append(f"problem.scenarios={scenarios}")
    if duration is not None:
        settings.append(f"problem.duration={duration}")
    settings.append('problem.dtype="float32"')
    cfg = study_file.override(cfg, settings)
    grid = cfg["sweep"]["grid"]
    points = sweep.grid(
        **{
            k: np.linspace(v["start"], v["stop"], points_per_axis)
            for k, v in grid.items()
            if isinstance(v, dict)
        }
    )
    with jax.default_device(dev):
        prob = study_file.problem(cfg)
        out = sweep.run(
            study_file.evaluator(prob), points, chunk=64, data=prob.data, devices=[dev],
            progress=False,
        )  # fmt: skip
    return np.asarray(out["loss"], float)


def check(name, error, tolerance):
    error = float(error)
    return {"name": name, "max_error": error, "tolerance": tolerance, "ok": error <= tolerance}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--devices", default="gpu,cpu", help="DEVICE,REFERENCE (e.g. gpu,cpu)")
    ap.add_argument("--experiments", default=",".join(experiments.NAMES))
    ap.add_argument("--duration", type=float, help="[s] per experiment (default: the paper's)")
    ap.add_argument("--points", type=int, default=64, help="sweep points (a square grid)")
    ap.add_argument("--scenarios", type=int, help="study scenarios (default: the study's)")
    ap.add_argument("--study-duration", type=float, help="[s] (default: the study's)")
    ap.add_argument(
        "--same-method",
        choices=["jacobi", "gram"],
        help="use this singular-value method on both devices (default: 'auto', each "
        "platform's own: gram on the CPU, jacobi on the GPU), to separate the platform's "
        "round-off from the method's",
    )
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    if args.same_method:
        from jaxcollab import dls

        pick = {"jacobi": 1, "gram": 0}[args.same_method]
        dls._per_platform = lambda cpu, other, *xs: (cpu, other)[pick](*xs)

    if jax.config.jax_enable_x64:
        sys.exit("gpu_check compares float32 runs: unset JAX_ENABLE_X64")
    dev, ref = (device(s) for s in args.devices.split(","))
    side = int(round(np.sqrt(args.points)))
    if side * side != args.points:
        sys.exit(f"--points must be a square, got {args.points}")
    checks = []
    t0 = time.perf_counter()
    kind = lambda d: f"{d.platform}:{d.device_kind}"
    result = {"device": kind(dev), "reference": kind(ref), "dtype": "float32",
              "singular_values": args.same_method or "auto"}  # fmt: skip

    def write(complete):
        """The JSON so far (after every check: a run cut short still leaves its part)."""
        result.update(checks=checks, complete=complete)
        result["ok"] = complete and all(c["ok"] for c in checks)
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(result, indent=2) + "\n")

    for name in args.experiments.split(","):
        a, times, ts = experiment_on(dev, name, args.duration)
        a_ref, times_ref, _ = experiment_on(ref, name, args.duration)
        checks.append(check(f"{name}: a", np.max(np.abs(a - a_ref)), A_TOL))
        checks.append(
            check(f"{name}: event instants [samples]", time_error(times, times_ref) / ts,
                  EVENT_SAMPLES)
        )  # fmt: skip
        print(f"{name}: {checks[-2]['max_error']:.2e} (a), {checks[-1]['max_error']:g} samples "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)  # fmt: skip
        write(False)
    loss = study_on(dev, side, args.scenarios, args.study_duration)
    loss_ref = study_on(ref, side, args.scenarios, args.study_duration)
    rel = np.abs(loss - loss_ref) / np.maximum(np.abs(loss_ref), np.finfo(np.float32).tiny)
    rel = np.where(np.isnan(loss) | np.isnan(loss_ref), np.inf, rel)
    checks.append(check(f"{STUDY.name}: {args.points}-point sweep loss (relative)", rel.max(),
                        LOSS_RTOL))  # fmt: skip
    result["sweep_losses"] = {"device": loss.tolist(), "reference": loss_ref.tolist()}
    write(True)
    print(f"{'check':<58} {'max error':>11} {'tolerance':>10}  ok")
    for c in checks:
        print(f"{c['name']:<58} {c['max_error']:11.3g} {c['tolerance']:10.3g}  {c['ok']}")
    status = "ok" if result["ok"] else "FAILED"
    print(f"{kind(dev)} vs {kind(ref)}: {status} ({time.perf_counter() - t0:.0f} s)")
    sys.exit(0 if result["ok"] else 1)


if __name__ == "__main__":
    main()
