"""One gradient-tuning step at two batch sizes: time per step and peak memory for
4 scenarios x 4 starts and 1,024 scenarios x 8 starts (6 s horizon), and their ratio
(target on one GPU: <= 3x).

The step is :func:`jaxcollab.studies.tuning.make_tuning_step` (Adam on ``m_th`` and
``d_th``) of ``tuning/mth_dth.toml``'s loss, its batch sized for the device
(:func:`jaxcollab.studies.tuning.auto_chunk`: all scenarios in one pass if they fit).
Time is the median of a few warm calls; memory is XLA's account of the compiled step
(``memory_analysis``) and, where the device reports it, the peak in use. Prints a
table and writes ``{"device", "machine", "records", "ratio", "target_ratio",
"complete"}``, rewritten after every record.

    python benchmarks/tuning_step.py --json benchmarks/results/tuning_step.json
    python benchmarks/tuning_step.py --small   # a quick check (CPU)
"""

# isort: off
import jaxcollab  # noqa: F401  (first: it sets the CPU XLA flag before jax is imported)
# isort: on

import argparse
import time
from pathlib import Path

import _common
import jax
import numpy as np
import optax

from jaxcollab.studies import study_file, tuning

ROOT = Path(__file__).resolve().parent.parent
SIZES = ((4, 4), (1024, 8))  # (scenarios, starts)
SMALL = ((2, 2), (8, 4))


def measure(cfg, scenarios, starts, horizon, calls):
    # float32, what a GPU tunes in (the study itself is float64, the CPU's reference).
    problem = dict(cfg["problem"], duration=horizon, scenarios=scenarios, dtype="float32")
    prob = study_file.problem(dict(cfg, problem=problem))
    if jax.device_count() > 1 and scenarios % jax.device_count() == 0:
        prob = prob.shard()
    names = ("m_th", "d_th")
    reparam = tuning.Reparam.create(names, prob.params)
    box = {"m_th": np.linspace(0.03, 0.09, starts), "d_th": np.linspace(0.03, 0.22, starts)}
    us = [
        reparam.from_params(prob.params.replace(**{n: box[n][k] for n in names}))
        for k in range(starts)
    ]
    dtype = prob.local.dtype
    u = prob.replicated({n: np.asarray([np.asarray(x[n]) for x in us], dtype) for n in names})
    optimizer = optax.adam(0.1)
    opt_state = prob.replicated(jax.tree.map(np.asarray, optimizer.init(u)))
    lam = prob.zero_multipliers(starts)  # as tuning.tune places them
    t0 = time.perf_counter()
    sized, compiled = tuning.auto_chunk(prob, reparam, optimizer, u, opt_state, lam)
    step = tuning.make_tuning_step(sized, reparam, optimizer)
    compiled = compiled or step.lower(u, opt_state, lam).compile()
    compile_s = time.perf_counter() - t0
    mem = compiled.memory_analysis()
    run = lambda: compiled(u, opt_state, lam, sized.data)
    out = jax.block_until_ready(run())
    step_s = _common.median_time(run, calls)
    stats = jax.local_devices()[0].memory_stats() or {}
    peak = stats.get("peak_bytes_in_use")
    return {
        "scenarios": scenarios,
        "starts": starts,
        "rollouts": scenarios * starts,
        "horizon_s": horizon,
        "chunk": sized.chunk or scenarios // sized.n_shards,
        "step_s": step_s,
        "compile_s": compile_s,
        "temp_mb": mem.temp_size_in_bytes / 1e6,
        "argument_mb": mem.argument_size_in_bytes / 1e6,
        "peak_mb": None if peak is None else peak / 1e6,
        "loss_finite": bool(np.all(np.isfinite(tuning._host(out[3])))),  # the objective
        "dtype": str(dtype),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", type=Path, default=ROOT / "tuning" / "mth_dth.toml")
    ap.add_argument("--horizon", type=float, default=6.0, help="[s]")
    ap.add_argument("--calls", type=int, default=3)
    ap.add_argument("--small", action="store_true", help=f"sizes {SMALL}, 0.3 s: a quick check")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    cfg = study_file.load(args.config)
    sizes, horizon = (SMALL, 0.3) if args.small else (SIZES, args.horizon)
    results = _common.Results(args.json, small=args.small, target_ratio=3.0)
    print(
        f"{'scenarios':>9} {'starts':>6} {'chunk':>6} {'step s':>8} {'compile s':>9} {'temp MB':>9} {'peak MB':>9}"
    )
    for scenarios, starts in sizes:
        r = results.add(measure(cfg, scenarios, starts, horizon, args.calls))
        peak = "-" if r["peak_mb"] is None else f"{r['peak_mb']:.0f}"
        print(
            f"{scenarios:9d} {starts:6d} {r['chunk']:6d} {r['step_s']:8.3f} {r['compile_s']:9.1f} "
            f"{r['temp_mb']:9.0f} {peak:>9}",
            flush=True,
        )
    rows = results.data["records"]
    ratio = rows[-1]["step_s"] / rows[0]["step_s"]
    results.done(ratio=ratio)
    print(f"step time {sizes[-1]} / {sizes[0]}: {ratio:.2f}x (target on one GPU: <= 3x)")


if __name__ == "__main__":
    main()
