"""Closed-loop rollout throughput: controller + plant steps per second against batch size.

Both plants (kinematic, MJX), float32, vmapped over parameters and initial states, one
jitted lax.scan each; beside the ceiling, ``mjx_physics``: ``mjx.step`` alone on the same
model (arm limits off, a small constant control), at full matmul precision as the
rollouts; and the baseline a user would otherwise write: a Python loop of MuJoCo C
``mj_step`` with a NumPy float64 controller (``tests/reference.py``), one environment at
a time. Prints a table and writes (or merges into) a JSON list of records ``{"plant",
"batch", "dtype", "device", "steps_per_s"}``; closed-loop MJX records also hold
``ratio_to_physics``, their rate over ``mjx_physics``'s at the same batch in this run.

    python benchmarks/rollout_throughput.py --json benchmarks/results/rollout_throughput.json
"""

# isort: off
import jaxcollab as jc  # first: it sets the CPU XLA flag before jax is imported
# isort: on


import argparse
import json
import os
import sys
import time
from pathlib import Path

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from jaxcollab import linalg, models, sim
from jaxcollab.sim import operators  # noqa: E402
from jaxcollab.sim._mjx import mjx  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
MODEL = models.path("mobile_lwr4")


def device_name():
    d = jax.devices()[0]
    return f"{d.platform}:{d.device_kind}"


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


def time_call(run, args):
    t0 = time.perf_counter()
    jax.block_until_ready(run(*args))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(run(*args))
    return time.perf_counter() - t0, compile_s


def baseline(steps):
    """MuJoCo C + the NumPy float64 reference controller, one environment, Python loop."""
    sys.path.insert(0, str(ROOT / "tests"))
    from reference import ReferenceController

    robot = jc.load_robot(MODEL)
    p = jc.ControllerParams.paper("operator")
    flat = {k: np.asarray(v, float) for k, v in p.flat().items()}
    flat.pop("axis_tol")
    box = robot.objects[0]
    ref = ReferenceController(
        str(MODEL),
        params=flat,
        arm_joints=list(robot.joint_names),
        objects=[
            {
                "type": "box",
                "frame": "base",
                "center": np.asarray(box.center),
                "R": np.asarray(box.R),
                "half_size": np.asarray(box.half_size),
            }
        ],
        q0=np.asarray(robot.q_home),
    )
    m = mujoco.MjModel.from_xml_path(str(MODEL))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    arm = [
        m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in robot.joint_names
    ]
    twist = np.asarray(
        operators.twist_profile(
            steps, 1e-3, speed=0.2, t_start=0.0, t_reverse=steps * 1e-3 / 2
        ).xdot_ref_base
    )
    t0 = time.perf_counter()
    for k in range(steps):
        out = ref.step(d.qpos[arm], xdot_ref_base=twist[k], base_pose=d.qpos[:3])
        c, s = np.cos(d.qpos[2]), np.sin(d.qpos[2])
        vx, vy, wz = out["xdot_base"]
        d.ctrl[:3] = (c * vx - s * vy, s * vx + c * vy, wz)
        d.ctrl[3:] = out["qdot"]
        mujoco.mj_step(m, d)
    return steps / (time.perf_counter() - t0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", default="1,16,256,1024,4096,16384")
    ap.add_argument(
        "--plants",
        default="mjx_physics,kinematic,mjx",
        help="comma list of mjx_physics, kinematic, mjx; PLANT:METHOD adds a run of that "
        "plant with that singular_values method only (e.g. mjx:gram)",
    )
    ap.add_argument("--steps", type=int, default=500, help="samples per rollout")
    ap.add_argument("--baseline-steps", type=int, default=2000)
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument(
        "--max-seconds",
        type=float,
        default=60.0,
        help="stop growing the batch once a run took longer",
    )
    ap.add_argument(
        "--singular-values", default="auto", help="comma list of auto, jacobi, gram, svd"
    )
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()

    device = device_name()
    robot = jc.load_robot(MODEL)
    params = jc.ControllerParams.paper("operator", dtype=jnp.float32)
    records = []
    if not args.no_baseline:
        rate = baseline(args.baseline_steps)
        records.append(
            dict(
                plant="mujoco_c_numpy",
                batch=1,
                dtype="float64",
                device=f"cpu:{os.cpu_count()} cores (Python loop)",
                steps_per_s=rate,
            )
        )
        print(f"baseline MuJoCo C + NumPy controller: {rate:,.0f} steps/s", flush=True)
    plants = [p.partition(":") for p in args.plants.split(",")]
    runs = [("mjx_physics", None)] if ("mjx_physics", "", "") in plants else []
    methods = args.singular_values.split(",")
    runs += [(p, s) for s in methods for p, _, m in plants if p != "mjx_physics" and not m]
    runs += [(p, m) for p, _, m in plants if m]
    physics = {}  # batch -> mjx_physics steps/s
    for plant_name, method in runs:
        config = jc.ControllerConfig.paper("operator", singular_values=method or "auto")
        plant = (
            sim.KinematicPlant()
            if plant_name == "kinematic"
            else sim.MjxPlant(
                mujoco.MjModel.from_xml_path(str(MODEL)),
                robot,
                joint_limits=False,
                dtype=jnp.float32,
            )
        )
        last = 0.0
        for batch in map(int, args.batches.split(",")):
            if last > args.max_seconds:  # the previous batch was already slow: stop
                print(f"{plant_name:>9} batch {batch:>6}: skipped (last run {last:.0f} s)")
                break
            try:
                if plant_name == "mjx_physics":
                    run, inputs = physics_only(robot, plant, args.steps, batch)
                else:
                    run, inputs = batched_rollout(robot, plant, config, params, args.steps, batch)
                seconds, compile_s = time_call(run, inputs)
            except Exception as e:  # out of memory: the largest batch that fits is the last
                print(
                    f"{plant_name:>9} batch {batch:>6}: failed ({type(e).__name__}: {str(e)[:120]})"
                )
                break
            rate = batch * args.steps / seconds
            last = seconds
            record = dict(
                plant=plant_name, batch=batch, dtype="float32", device=device, steps_per_s=rate
            )
            if plant_name == "mjx_physics":
                physics[batch] = rate
            else:
                record["singular_values"] = method
            if plant_name == "mjx" and batch in physics:
                record["ratio_to_physics"] = rate / physics[batch]
            records.append(record)
            ratio = (
                f", {record['ratio_to_physics']:.2f}x physics"
                if "ratio_to_physics" in record
                else ""
            )
            print(
                f"{plant_name:>11} {method or '':>6} batch {batch:>6}: {rate:14,.0f} steps/s "
                f"({seconds:.3f} s run, {compile_s:.1f} s compile{ratio})",
                flush=True,
            )
    if args.json:
        old = json.loads(args.json.read_text()) if args.json.exists() else []
        keep = [
            r
            for r in old
            if r["device"] != device
            and not (r["plant"] == "mujoco_c_numpy" and not args.no_baseline)
        ]
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(keep + records, indent=2) + "\n")


if __name__ == "__main__":
    main()
