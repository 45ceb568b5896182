"""Latency of the AOT-compiled controller step from Python, and the 1 kHz loop.

In one run: >= 100,000 calls of ``compiled_step.CompiledStep`` (float64, with the
safety layer, as ``jaxcollab run``; the process set up by
``compiled_step.configure_cpu``: pinned to one core, inline dispatch, no Eigen pool)
beside the same step in plain NumPy float64 (``jaxcollab.reference``); where the time
goes (an empty AOT call, the same arguments through an identity, the step inside
``lax.scan``); the same compiled step in a child process left at JAX's defaults; the
loop at 1 kHz for 60 s against the loopback robot (a separate process pinned to the
other core), spinning as ``jaxcollab run`` does (``--fifo N``: both under SCHED_FIFO
N); and the *floor loop* in the same run: the same loop, processes and pinning, with
the step replaced by a busy wait of the step's median (``floor_*`` keys). With
``--variants``, also the loop without the collector frozen and without mlockall
and without warming the step's caches before each deadline (``variants``, shorter runs). Records the load average (the machine is shared:
compare the loop with its floor, in one run). About 3 min.

    python benchmarks/step_latency.py --json benchmarks/results/step_latency.json
"""

import argparse
import gc
import json
import logging
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

# isort: off
from jaxcollab.realtime import compiled_step  # imports jax without starting its backend
import _common  # benchmarks/, beside this script
# isort: on

ROOT = Path(__file__).resolve().parent.parent
MODEL = ROOT / "models" / "mobile_lwr4.xml"


def timed(fn, xs, calls):
    """Wall time of each call ``fn(xs[i % len(xs)])`` [µs], collector off."""
    for i in range(min(calls, 2000)):
        fn(xs[i % len(xs)])
    gc.collect()
    gc.disable()
    t = np.empty(calls)
    for i in range(calls):
        x = xs[i % len(xs)]
        t0 = time.perf_counter()
        fn(x)
        t[i] = time.perf_counter() - t0
    gc.enable()
    return t * 1e6


def stats(t, prefix=""):
    q = lambda p: float(np.percentile(t, p))
    return {
        f"{prefix}median_us": q(50),
        f"{prefix}p99_us": q(99),
        f"{prefix}p999_us": q(99.9),
        f"{prefix}max_us": float(t.max()),
    }


def inputs(robot, n, seed=0):
    """Packed inputs along a slow wiggle of the arm, with an operator's wrench."""
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None] * 1e-3
    q = np.asarray(robot.q_home) + 0.2 * np.sin(2 * np.pi * 0.5 * t + rng.uniform(0, 6, 7))
    h = np.concatenate([5 * np.cos(t + rng.uniform(0, 6, 3)), 0.5 * np.sin(t) * np.ones(3)], 1)
    return [compiled_step.pack_inputs(robot, q[i], h_ext=h[i]) for i in range(n)]


def setup():
    import jaxcollab as jc

    robot = jc.load_robot(MODEL)
    params = jc.ControllerParams.paper("operator")
    config = jc.ControllerConfig.paper("operator", deactivation_start="last", axis_distance="ray")
    state = jc.init(robot, params, robot.q_home, config)
    return robot, params, config, compiled_step.CompiledStep(robot, params, state, config)


class BusyStep:
    """The floor: a stand-in for the compiled step that busy-waits ``seconds`` and
    returns zero commands with ``ok = 1`` (no safety layer: the loop zeroes faults)."""

    safety = None

    def __init__(self, compiled, seconds):
        self.robot, self.shape, self.config = compiled.robot, compiled.shape, compiled.config
        self.seconds = seconds
        self.y = np.zeros(self.robot.nj + 11)
        self.y[self.robot.nj + 9] = 1.0

    def restart(self, q0):
        pass

    def __call__(self, x):
        end = time.perf_counter() + self.seconds
        while time.perf_counter() < end:
            pass
        return self.y


def breakdown(compiled, xs):
    """Where the time goes: an empty call, the step's arguments alone, the arithmetic."""
    import jax

    empty = jax.jit(lambda x: x).lower(xs[0]).compile()
    ident = jax.jit(lambda x, *s: (x[:17], *s)).lower(xs[0], *compiled._state).compile()
    state = compiled._state
    return {
        "empty_call_median_us": float(np.median(timed(lambda x: np.asarray(empty(x)), xs, 20000))),
        "same_arguments_median_us": float(
            np.median(timed(lambda x: np.asarray(ident(x, *state)[0]), xs, 20000))
        ),
        "in_scan_per_step_us": _scan_per_step(compiled, np.stack(xs[:2000])),
    }


def _scan_per_step(compiled, X):
    """The step's arithmetic: the same tick inside ``lax.scan`` over len(X) samples [µs]."""
    import jax

    from jaxcollab import controller

    robot, params, config = compiled.robot, compiled.params, compiled.config

    def body(s, x):
        s, out = controller.step(robot, params, s, compiled_step._unpack_inputs(robot, x), config)
        return s, out.qdot

    run = jax.jit(lambda s, X: jax.lax.scan(body, s, X)[1])
    s = compiled.state
    jax.block_until_ready(run(s, X))
    best = []
    for _ in range(5):
        t0 = time.perf_counter()
        jax.block_until_ready(run(s, X))
        best.append((time.perf_counter() - t0) / len(X))
    return float(np.min(best) * 1e6)


def numpy_step(robot, params, config):
    """The same step in plain NumPy float64 (the test oracle), as ``f(x)``."""
    from jaxcollab.reference import reference_for

    ref = reference_for(MODEL, robot, params, config, np.asarray(robot.q_home))
    nj = robot.nj
    return lambda x: ref.step(
        x[:nj], h_ext=x[nj : nj + 6], base_pose=x[nj + 18 :], xdot_ref_tool=x[nj + 6 : nj + 12]
    )


def run_loop(compiled, duration, core, priority, prefix="loop_", cfg_changes=None):
    """The 1 kHz loop for ``duration`` s against ``jaxcollab robot-sim`` on ``core``,
    both under SCHED_FIFO at ``priority`` where permitted (0: not)."""
    import dataclasses

    from jaxcollab.realtime import loop
    from jaxcollab.realtime.bridge import UdpBridge

    logging.getLogger("jaxcollab.realtime.loop").setLevel(logging.ERROR)  # counted in the summary

    cmd = [sys.executable, "-m", "jaxcollab.cli", "robot-sim", "--port", "0"]
    cmd += ["--duration", str(duration + 1.0)]
    # taskset/chrt rather than a preexec_fn: no fork of this multithreaded process.
    cmd = (["chrt", "-f", str(priority)] if priority else []) + cmd
    cmd = (["taskset", "-c", str(core)] if core is not None else []) + cmd
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    host, port = proc.stdout.readline().split()[-1].rsplit(":", 1)
    bridge = UdpBridge((host, int(port)), compiled.robot.nj)
    fifo = bool(priority) and compiled_step.fifo(priority)
    cfg = loop.LoopConfig(spin=0.2e-3) if fifo else loop.LoopConfig()  # as jaxcollab run
    cfg = dataclasses.replace(cfg, **(cfg_changes or {}))
    try:
        rec = loop.run(bridge, compiled, duration=duration, config=cfg)
    finally:
        bridge.close()
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    robot = json.loads(proc.communicate(timeout=60)[0].strip().splitlines()[-1])
    s = loop.summary(rec)
    out = {f"{prefix}{k}": v for k, v in s.items()}
    keep = ("commands_lost", "commands_dropped", "sim_overruns")
    out[f"{prefix}robot"] = {k: robot[k] for k in keep}
    out[f"{prefix}measurements_dropped"] = bridge.receiver.dropped
    out[f"{prefix}fifo_priority"] = priority if fifo else None
    out[f"{prefix}freeze_gc"] = cfg.freeze_gc
    return out, rec


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=100_000)
    ap.add_argument("--numpy-calls", type=int, default=5000)
    ap.add_argument("--loop-duration", type=float, default=60.0, help="[s]; 0: no loop")
    ap.add_argument("--core", type=int, default=(os.cpu_count() or 1) - 1, help="-1: no pinning")
    ap.add_argument("--fifo", type=int, default=0, help="loop's SCHED_FIFO priority; 0: spin")
    ap.add_argument("--variants", type=float, default=0.0, help="[s] per variant run; 0: none")
    ap.add_argument("--defaults", action="store_true", help="JAX defaults, step only (child)")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--plot", type=Path, help="loop timing histograms (PNG)")
    args = ap.parse_args()
    began, load_before = time.perf_counter(), os.getloadavg()
    core = None if args.core < 0 or args.defaults else args.core
    applied = {"pinned_core": None} if args.defaults else compiled_step.configure_cpu(core)
    import jax

    jax.config.update("jax_enable_x64", True)
    robot, params, config, compiled = setup()
    xs = inputs(robot, 10_000)
    t = timed(compiled, xs, args.calls)
    result = {"calls": args.calls, **stats(t), "dtype": "float64"}
    if args.defaults:
        print(json.dumps(result))
        return
    t_np = timed(numpy_step(robot, params, config), xs, args.numpy_calls)
    result |= {"numpy_median_us": float(np.median(t_np)), "numpy_calls": args.numpy_calls}
    result["numpy_over_compiled"] = result["numpy_median_us"] / result["median_us"]
    result |= breakdown(compiled, xs)
    child = [sys.executable, __file__, "--defaults", "--calls", "20000"]
    result["jax_defaults"] = json.loads(
        subprocess.run(child, capture_output=True, text=True, check=True)
        .stdout.strip()
        .splitlines()[-1]
    )
    if args.loop_duration > 0:
        from jaxcollab.realtime import loop

        other = None if core is None else (core + 1) % (os.cpu_count() or 1)
        result["mlockall"] = loop.lock_memory()  # as jaxcollab run
        loop_result, rec = run_loop(compiled, args.loop_duration, other, args.fifo)
        result |= loop_result
        busy = BusyStep(compiled, result["median_us"] * 1e-6)
        floor, _ = run_loop(busy, args.loop_duration, other, args.fifo, prefix="floor_")
        result |= floor
        ticks = result["loop_ticks"]
        result["targets"] = {
            "loop_compute_p999_us <= 150": result["loop_compute_p999_us"] <= 150,
            "missed <= floor + 0.05% of ticks": result["loop_missed_deadlines"]
            <= result["floor_missed_deadlines"] + 5e-4 * ticks,
            "longest stall <= 2x floor": result["loop_longest_stall_us"]
            <= 2 * result["floor_longest_stall_us"],
            "median_us <= 50": result["median_us"] <= 50,
            "numpy_over_compiled >= 8": result["numpy_over_compiled"] >= 8,
        }
        if args.variants > 0:
            import ctypes

            variants = {}
            runs = (
                ("no_gc_freeze", {"freeze_gc": False}),
                ("no_warm", {"warm_before": None}),
                ("all", {}),
            )
            for name, changes in runs:
                r, _ = run_loop(compiled, args.variants, other, args.fifo, "", changes)
                variants[name] = r
            if result["mlockall"]:
                ctypes.CDLL(None).munlockall()
                variants["no_mlockall"], _ = run_loop(compiled, args.variants, other, args.fifo, "")
            keys = ("missed_deadlines", "longest_stall_us", "compute_median_us", "compute_p999_us")
            result["variants"] = {
                n: {k: v[k] for k in ("ticks", *keys)} for n, v in variants.items()
            }
        if args.plot:
            from jaxcollab.realtime import loop

            loop.plot(rec, args.plot)
    result |= {
        "pinned": core is not None,
        **applied,
        "loadavg_before": load_before,
        "loadavg_after": os.getloadavg(),
        "machine": f"{_common.cpu_model()}, {os.cpu_count()} cores, jax {jax.__version__}",
        "runtime_s": time.perf_counter() - began,
    }
    print(json.dumps(result, indent=2))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
