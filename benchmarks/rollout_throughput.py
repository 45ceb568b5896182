"""Closed-loop rollout throughput: controller + plant steps per second against batch size.

Both plants (kinematic, MJX), float32, vmapped over parameters and initial states, one
jitted lax.scan each; beside the ceiling, ``mjx_physics``: ``mjx.step`` alone on the same
model (arm limits off, a small constant control), at full matmul precision as the
rollouts; and the baseline a user would otherwise write (``--baseline``): a Python loop
of MuJoCo C ``mj_step`` and the jitted ``jaxcollab.step``, one environment at a time.

A run is ``PLANT[:METHOD]`` (``--runs``): PLANT in mjx_physics, kinematic, mjx; METHOD a
``singular_values`` method (default auto).
Each record: ``{"plant", "method", "batch", "steps", "dtype", "device", "steps_per_s",
"seconds", "compile_s"}``, closed-loop MJX ones with ``ratio_to_physics`` (over
``mjx_physics`` at the same batch in this run); the file (``{"device", "machine",
"records", "complete"}``) is rewritten after every record. ``--hlo DIR`` keeps each
compiled program's HLO text.

    python benchmarks/rollout_throughput.py --baseline --json benchmarks/results/rollout_throughput.json
"""

# isort: off
import jaxcollab as jc  # first: it sets the CPU XLA flag before jax is imported
# isort: on

import argparse
import time
from pathlib import Path

import _common
import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxcollab import linalg, models, sim
from jaxcollab.sim import operators
from jaxcollab.sim._mjx import mjx

MODEL = models.path("mobile_lwr4")
DEFAULT_RUNS = "mjx_physics,mjx,kinematic"


def batched_rollout(robot, plant, config, params, steps, batch):
    """A jitted rollout of ``batch`` variants (m_th and initial joints differ)."""
    rollout = sim.make_rollout(robot, config, plant)
    scenario = jax.tree.map(
        jnp.asarray,
        operators.twist_profile(
            steps, config.ts, speed=0.2, t_start=0.0, t_reverse=steps * config.ts / 2
        ),
    )
    rng = np.random.default_rng(0)
    m_th = jnp.asarray(rng.uniform(0.06, 0.1, batch), jnp.float32)
    ps = jax.vmap(lambda v: params.replace(m_th=v))(m_th)
    q0 = jnp.asarray(np.asarray(robot.q_home) + rng.normal(0, 0.02, (batch, robot.nj)), jnp.float32)
    qb0 = jnp.zeros((batch, 3), jnp.float32)

    @jax.jit
    def run(ps, q0, qb0):
        traj = jax.vmap(rollout, in_axes=(0, None, 0, 0))(ps, scenario, q0, qb0)
        return traj.q[:, -1], jnp.sum(traj.base_cmd)  # keep outputs small

    return run, (ps, q0, qb0)


def physics_only(robot, plant, steps, batch):
    """``steps`` of ``mjx.step`` alone on ``batch`` copies of the plant's model (the
    initial joints differ), a small constant control on every actuator."""
    rng = np.random.default_rng(0)
    q0 = jnp.asarray(np.asarray(robot.q_home) + rng.normal(0, 0.02, (batch, robot.nj)), jnp.float32)
    qb0 = jnp.zeros((batch, 3), jnp.float32)

    @jax.jit
    @linalg.full_precision
    def run(q0, qb0):
        def one(q0, qb0):
            d = plant.init(robot, q0, qb0).data  # the MJX data, without the setpoints
            d = d.replace(ctrl=jnp.full_like(d.ctrl, 0.01))
            with jax.numpy_rank_promotion("allow"):
                d = jax.lax.fori_loop(0, steps, lambda _, d: mjx.step(plant.mx, d), d)
            return d.qpos

        return jax.vmap(one)(q0, qb0)

    return run, (q0, qb0)


def baseline(steps):
    """MuJoCo C ``mj_step`` + the jitted ``jaxcollab.step`` from Python, one environment."""
    robot = jc.load_robot(MODEL)
    params = jc.ControllerParams.paper("operator")
    config = jc.ControllerConfig.paper("operator")
    m = mujoco.MjModel.from_xml_path(str(MODEL))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    arm = [m.jnt_qposadr[m.joint(n).id] for n in robot.joint_names]
    twist = np.asarray(
        operators.twist_profile(
            steps, 1e-3, speed=0.2, t_start=0.0, t_reverse=steps * 1e-3 / 2
        ).xdot_ref_base
    )
    state = jc.init(robot, params, d.qpos[arm], config)
    inputs = jc.ControllerInputs.create(d.qpos[arm])
    jc.step(robot, params, state, inputs, config)  # compile
    t0 = time.perf_counter()
    for k in range(steps):
        inputs = inputs._replace(q=d.qpos[arm], xdot_ref_base=twist[k], q_base=d.qpos[:3])
        state, out = jc.step(robot, params, state, inputs, config)
        vx, vy, wz = np.asarray(out.xdot_base)
        c, s = np.cos(d.qpos[2]), np.sin(d.qpos[2])
        d.ctrl[:3] = (c * vx - s * vy, s * vx + c * vy, wz)
        d.ctrl[3:] = np.asarray(out.qdot)
        mujoco.mj_step(m, d)
    return steps / (time.perf_counter() - t0)


def measure(run, inputs, hlo=None):
    """``(seconds, compile_s)`` of one warm call; the compiled HLO written to ``hlo``."""
    t0 = time.perf_counter()
    compiled = run.lower(*inputs).compile()
    compile_s = time.perf_counter() - t0
    if hlo is not None:
        hlo.parent.mkdir(parents=True, exist_ok=True)
        hlo.write_text(compiled.as_text())
    jax.block_until_ready(compiled(*inputs))
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(*inputs))
    return time.perf_counter() - t0, compile_s


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", default="1,16,256,1024,4096,16384")
    ap.add_argument("--runs", default=DEFAULT_RUNS, help="comma list of PLANT[:METHOD]")
    ap.add_argument("--steps", type=int, default=500, help="samples per rollout")
    ap.add_argument("--baseline", action="store_true", help="also the one-environment loop")
    ap.add_argument("--baseline-steps", type=int, default=2000)
    ap.add_argument(
        "--max-seconds",
        type=float,
        default=60.0,
        help="stop growing the batch once a run took longer",
    )
    ap.add_argument(
        "--budget-s", type=float, help="start no further run once this much time has passed"
    )
    ap.add_argument("--hlo", type=Path, help="folder for the compiled programs' HLO")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()

    device = _common.device_name()
    robot = jc.load_robot(MODEL)
    params = jc.ControllerParams.paper("operator", dtype=jnp.float32)
    results = _common.Results(args.json, steps=args.steps)
    if args.baseline:
        rate = baseline(args.baseline_steps)
        results.add(dict(plant="mujoco_c_jc_step", method="auto", batch=1, dtype="float64",
                         device="cpu (Python loop)", steps_per_s=rate))  # fmt: skip
        print(f"baseline MuJoCo C + jaxcollab.step: {rate:,.0f} steps/s", flush=True)
    physics = {}  # batch -> mjx_physics steps/s
    start = time.perf_counter()
    for spec in args.runs.split(","):
        if args.budget_s and time.perf_counter() - start > args.budget_s:
            print(f"{spec}: not run (the {args.budget_s:.0f} s budget is spent)", flush=True)
            results.set(skipped=results.data.get("skipped", []) + [spec])
            continue
        plant_name, _, method = spec.partition(":")
        method = method or "auto"
        config = jc.ControllerConfig.paper("operator", singular_values=method)
        plant = (
            sim.KinematicPlant()
            if plant_name == "kinematic"
            else sim.MjxPlant(
                mujoco.MjModel.from_xml_path(str(MODEL)), robot, joint_limits=False,
                dtype=jnp.float32,
            )
        )  # fmt: skip
        last = 0.0
        for batch in map(int, args.batches.split(",")):
            if last > args.max_seconds:  # the previous batch was already slow: stop
                print(f"{spec:>16} batch {batch:>7}: skipped (last run {last:.0f} s)")
                break
            hlo = args.hlo and args.hlo / f"{plant_name}_{method}_{batch}.hlo.txt"
            try:
                if plant_name == "mjx_physics":
                    run, inputs = physics_only(robot, plant, args.steps, batch)
                else:
                    run, inputs = batched_rollout(robot, plant, config, params, args.steps, batch)
                seconds, compile_s = measure(run, inputs, hlo)
            except Exception as e:  # out of memory: the largest batch that fits is the last
                print(f"{spec:>16} batch {batch:>7}: failed ({type(e).__name__}: {str(e)[:160]})")
                break
            last = seconds
            rate = batch * args.steps / seconds
            record = dict(
                plant=plant_name, method=None if plant_name == "mjx_physics" else method,
                batch=batch, steps=args.steps, dtype="float32", device=device,
                steps_per_s=rate, seconds=seconds, compile_s=compile_s,
            )  # fmt: skip
            if plant_name == "mjx_physics":
                physics[batch] = rate
            elif plant_name == "mjx" and batch in physics:
                record["ratio_to_physics"] = rate / physics[batch]
            results.add(record)
            ratio = (
                f", {record['ratio_to_physics']:.2f}x physics"
                if "ratio_to_physics" in record
                else ""
            )
            print(
                f"{spec:>16} batch {batch:>7}: {rate:14,.0f} steps/s "
                f"({seconds:.3f} s run, {compile_s:.1f} s compile{ratio})",
                flush=True,
            )
    results.done()


if __name__ == "__main__":
    main()
