"""The GPU against the CPU, float32, one method on both: the five paper experiments, a
sweep of a study and batched MJX steps, each checked within a floor the CPU measures.

Three sides compute the same items: the GPU (this process), and, in two child
processes running meanwhile, the CPU in float32 (the reference) and the CPU in
float64. Both sides use one singular-value method (``--method``: ``jacobi``, the plain
jnp path ``"auto"`` takes on the GPU, or ``gram``). The *floor* of a quantity is how
far float32 round-off alone moves it on the CPU: CPU float32 against CPU float64.
If the GPU's own round-off is like the CPU's, GPU against CPU float32 stays within
twice the floor (triangle inequality through float64); each tolerance is
``max(FLOOR_FACTOR x floor, a minimum)``, floor and tolerance both in the JSON:

- per experiment: ``a`` (n, 6), the first event's instant, and all event instants
  [samples] (where float32 alone changes how many events there are, the floor is
  unbounded and the check says ``"checked": false``);
- the study's losses over a ``--points`` grid (relative);
- ``--mjx-envs`` MJX models stepped ``--mjx-steps`` times from home under random
  commands within the servos' force range (qpos).

Writes ``{"device", "reference", "method", "floor_factor", "checks": [{"name",
"error", "floor", "tolerance", "checked", "ok"}], "seconds", "complete", "ok"}``
after every check; exits 1 when one fails.

    python benchmarks/gpu_check.py --json $OUT/gpu_check.json     # on the GPU machine
    GPU_SMOKE=1 JAX_PLATFORMS=cpu python benchmarks/gpu_check.py --smoke --json /tmp/c.json
"""

# isort: off
import jaxcollab  # noqa: F401  (first: it sets the CPU XLA flag before jax is imported)
# isort: on

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _common
import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxcollab import dls, linalg, models
from jaxcollab.sim._mjx import mjx
from jaxcollab.studies import experiments, study_file, sweep

ROOT = Path(__file__).resolve().parent.parent
STUDY = ROOT / "tuning" / "mth_dth.toml"
FLOOR_FACTOR = 3  # 2 from the triangle inequality; 3: the GPU's round-off may be 1.5x the CPU's
MINIMUM = {"a": 1e-4, "samples": 2, "loss": 1e-5, "qpos": 1e-6}  # where the floor is ~0
SIDES = {"cpu32": ("cpu", "float32"), "cpu64": ("cpu", "float64")}
SMOKE = dict(duration=0.3, points=4, scenarios=1, study_duration=0.3, mjx_envs=4, mjx_steps=20)


def use_method(method):
    """``"auto"`` resolves to ``method`` on every platform in this process."""
    pick = {"jacobi": 1, "gram": 0}[method]
    dls._per_platform = lambda cpu, other, *xs: (cpu, other)[pick](*xs)


def first_time(times):
    values = [v for x in times.values() for v in (x if isinstance(x, list) else [x])]
    values = [v for v in values if v is not None]
    return min(values) if values else None


def experiment(name, dtype, duration):
    r = experiments.run(name, dtype=dtype, duration=duration)
    times = {**r.instants, **r.events}
    return {"a": np.asarray(r.traj.out.a, float)}, {"times": times, "ts": r.config.ts}


def study(dtype, points_per_axis, scenarios, duration):
    settings = [f'problem.dtype="{dtype}"']
    settings += [f"problem.scenarios={scenarios}"] if scenarios else []
    settings += [f"problem.duration={duration}"] if duration else []
    cfg = study_file.override(study_file.load(STUDY), settings)
    grid = cfg["sweep"]["grid"]
    points = sweep.grid(
        **{
            k: np.linspace(v["start"], v["stop"], points_per_axis)
            for k, v in grid.items()
            if isinstance(v, dict)
        }
    )
    prob = study_file.problem(cfg)
    out = sweep.run(
        study_file.evaluator(prob), points, chunk=64, data=prob.data,
        devices=[jax.devices()[0]], progress=False,
    )  # fmt: skip
    return {"loss": np.asarray(out["loss"], float)}, {}


def mjx_steps(dtype, envs, steps):
    """qpos after ``steps`` MJX steps of ``envs`` copies of the bundled LWR4, each
    under its own constant command within ±0.1 (no servo saturates: models/README)."""
    m = mujoco.MjModel.from_xml_path(str(models.path()))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    ctrl = np.random.default_rng(0).uniform(-0.1, 0.1, (envs, m.nu))
    with jax.numpy_rank_promotion("allow"):
        mx = mjx.put_model(m)
        dx = jax.tree.map(
            lambda x: x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x,
            mjx.put_data(m, d),
        )

    @jax.jit
    @linalg.full_precision  # as the library's MJX plant: no TF32 (docs/gpu.md)
    def run(ctrl):
        def one(u):
            with jax.numpy_rank_promotion("allow"):
                return jax.lax.fori_loop(
                    0, steps, lambda _, x: mjx.step(mx, x), dx.replace(ctrl=u)
                ).qpos

        return jax.vmap(one)(ctrl)

    return {"qpos": np.asarray(run(jnp.asarray(ctrl, dtype)), float)}, {}


def items(args):
    """``(name, compute(dtype))`` of every item, in the order they are checked (the
    cheapest first: a run cut short by its time limit keeps the most checks)."""
    side = int(round(np.sqrt(args.points)))
    out = [("mjx", lambda dt: mjx_steps(dt, args.mjx_envs, args.mjx_steps))]
    out.append(("study", lambda dt: study(dt, side, args.scenarios, args.study_duration)))
    return out + [(n, lambda dt, n=n: experiment(n, dt, args.duration)) for n in args.experiments]


def compute_side(args, side, folder):
    """Every item on this process's default device, each saved as soon as it is done
    (``{side}_{item}.npz`` and ``.json``, the latter written last)."""
    dtype = SIDES.get(side, (None, "float32"))[1]
    for name, compute in items(args):
        t0 = time.perf_counter()
        arrays, meta = compute(jnp.dtype(dtype))
        np.savez(folder / f"{side}_{name}.npz", **arrays)
        meta["seconds"] = time.perf_counter() - t0
        _common.write_json(folder / f"{side}_{name}.json", meta)
        print(f"{side} {name}: {meta['seconds']:.1f} s", flush=True)


def load(folder, side, name, deadline):
    path = folder / f"{side}_{name}.json"
    while not path.exists():
        if time.time() > deadline:
            raise TimeoutError(f"{side} gave no {name} in time")
        time.sleep(0.5)
    arrays = dict(np.load(folder / f"{side}_{name}.npz"))
    return arrays, json.loads(path.read_text())


def time_error(a, b):
    """Largest difference of two event records [s]; inf where one has an event the
    other lacks, or a different number of them."""
    worst = 0.0
    for k in sorted(set(a) | set(b)):
        xs, ys = ([v] if not isinstance(v, list) else v for v in (a.get(k), b.get(k)))
        if len(xs) != len(ys):
            return float("inf")
        for u, v in zip(xs, ys):
            if (u is None) != (v is None):
                return float("inf")
            if u is not None:
                worst = max(worst, abs(u - v))
    return worst


def check(name, error, floor, minimum):
    """A check of ``error`` within ``max(FLOOR_FACTOR floor, minimum)``; unbounded
    floor: not checkable (float32 round-off alone changes it)."""
    checked = bool(np.isfinite(floor))
    tolerance = max(FLOOR_FACTOR * floor, minimum) if checked else None
    ok = (not checked) or bool(error <= tolerance)
    finite = lambda x: float(x) if np.isfinite(x) else None
    return {"name": name, "error": finite(error), "floor": finite(floor),
            "tolerance": tolerance, "checked": checked, "ok": ok}  # fmt: skip


def compare(name, dev, ref, f64):
    """The checks of one item: device vs CPU float32, floor CPU float32 vs float64."""
    (x, xm), (y, ym), (z, zm) = dev, ref, f64
    if name == "study":
        rel = lambda u: np.abs(u - y["loss"]) / np.maximum(np.abs(y["loss"]), 1e-30)
        return [check("study loss (relative)", rel(x["loss"]).max(), rel(z["loss"]).max(),
                      MINIMUM["loss"])]  # fmt: skip
    if name == "mjx":
        err = lambda u: np.abs(u["qpos"] - y["qpos"]).max()
        return [check("mjx qpos", err(x), err(z), MINIMUM["qpos"])]
    ts = ym["ts"]
    err_a = lambda u: np.abs(u["a"] - y["a"]).max()

    def first(m):
        u, v = first_time(m["times"]), first_time(ym["times"])
        if u is None or v is None:
            return 0.0 if u == v else float("inf")
        return abs(u - v) / ts

    events = lambda m: time_error(m["times"], ym["times"]) / ts
    return [
        check(f"{name}: a", err_a(x), err_a(z), MINIMUM["a"]),
        check(f"{name}: first event [samples]", first(xm), first(zm), MINIMUM["samples"]),
        check(f"{name}: events [samples]", events(xm), events(zm), MINIMUM["samples"]),
    ]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path)
    ap.add_argument("--method", choices=["jacobi", "gram"], default="jacobi")
    ap.add_argument("--experiments", default=",".join(experiments.NAMES))
    ap.add_argument("--duration", type=float, help="[s] per experiment (default: the paper's)")
    ap.add_argument("--points", type=int, default=64, help="study sweep points (a square)")
    ap.add_argument("--scenarios", type=int, help="study scenarios (default: the study's)")
    ap.add_argument("--study-duration", type=float, help="[s] (default: the study's)")
    ap.add_argument("--mjx-envs", type=int, default=64)
    ap.add_argument("--mjx-steps", type=int, default=300)
    ap.add_argument("--smoke", action="store_true", help=f"tiny sizes {SMOKE}")
    ap.add_argument("--timeout", type=float, default=450, help="[s] to wait for the CPU")
    ap.add_argument("--side", choices=sorted(SIDES), help=argparse.SUPPRESS)
    ap.add_argument(
        "--work", type=Path, help="folder for the sides' arrays (default: a temporary one)"
    )
    args = ap.parse_args()
    if args.smoke:
        for k, v in SMOKE.items():
            setattr(args, k, v)
    args.experiments = args.experiments.split(",")
    if int(round(np.sqrt(args.points))) ** 2 != args.points:
        sys.exit(f"--points must be a square, got {args.points}")
    use_method(args.method)
    if args.side:  # a CPU child
        if SIDES[args.side][1] == "float64":
            jax.config.update("jax_enable_x64", True)
        compute_side(args, args.side, args.work)
        return

    _common.require_gpu()
    if jax.config.jax_enable_x64:
        sys.exit("gpu_check compares float32 runs: unset JAX_ENABLE_X64")
    t0 = time.perf_counter()
    work = args.work or Path(tempfile.mkdtemp(prefix="gpu_check_"))
    work.mkdir(parents=True, exist_ok=True)
    for f in work.glob("*"):
        f.unlink()
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    children = [
        subprocess.Popen(
            [sys.executable, __file__, *sys.argv[1:], "--side", s, "--work", str(work)], env=env
        )  # fmt: skip  (a later --work overrides the first)
        for s in SIDES
    ]
    reference = f"cpu:{jax.devices('cpu')[0].device_kind}"
    result = _common.Results(
        args.json, reference=reference, method=args.method, dtype="float32",
        floor_factor=FLOOR_FACTOR, minimum=MINIMUM, checks=[], ok=False,
    )  # fmt: skip
    deadline = time.time() + args.timeout
    try:
        for name, compute in items(args):
            s0 = time.perf_counter()
            arrays, meta = compute(jnp.dtype("float32"))
            meta["seconds"] = time.perf_counter() - s0
            ref, f64 = (load(work, s, name, deadline) for s in SIDES)
            new = compare(name, (arrays, meta), ref, f64)
            result.data["checks"] += new
            result.add({"item": name, "seconds": {"device": meta["seconds"],
                        **{s: x[1]["seconds"] for s, x in zip(SIDES, (ref, f64))}}})  # fmt: skip
            for c in new:
                g = lambda x: "-" if x is None else f"{x:.3g}"
                print(f"{c['name']:<40} error {g(c['error']):>9} floor {g(c['floor']):>9} "
                      f"tolerance {g(c['tolerance']):>9} ok {c['ok']}", flush=True)  # fmt: skip
    finally:
        for c in children:
            try:
                c.wait(timeout=10)
            except subprocess.TimeoutExpired:
                c.kill()
    ok = all(c["ok"] for c in result.data["checks"])
    result.done(ok=ok, seconds=time.perf_counter() - t0)
    print(f"{_common.device_name()} vs {reference}: {'ok' if ok else 'FAILED'} "
          f"({time.perf_counter() - t0:.0f} s)")  # fmt: skip
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
