"""Time one controller step (and the kinematics behind it) on this machine.

Side by side in one run: a jitted ``jaxcollab.step`` called from Python (median, p99
over many calls) and the same step inside ``lax.scan`` (per step), in float64 and
float32, for each ``singular_values`` method (``auto`` is ``svd`` on the CPU; it
was ``gram`` when the committed ``step_timing.json`` was measured); our
pure-JAX kinematics against MJX's (``mjx.kinematics`` + ``com_pos`` + ``jac``) for the
same TCP Jacobian. Prints a table and writes ``{"device", "machine", "records",
"complete"}``, rewritten after every record.

    python benchmarks/step_timing.py --json benchmarks/results/step_timing.json
"""

# isort: off
import jaxcollab as jc  # first: it sets the CPU XLA flag before jax is imported
# isort: on


import argparse
import os
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import _common  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from jaxcollab import models  # noqa: E402
from jaxcollab.sim._mjx import mjx  # noqa: E402

MODEL = models.path("mobile_lwr4")


def per_call(fn, args, calls):
    """Wall time of each of ``calls`` Python calls of ``fn(*args)`` [µs]."""
    jax.block_until_ready(fn(*args))
    times = np.empty(calls)
    for i in range(calls):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times[i] = time.perf_counter() - t0
    return times * 1e6


def per_scan_step(body, carry, n, repeats=5):
    """Median over ``repeats`` of (time of an n-step lax.scan) / n [µs]."""
    run = jax.jit(lambda c: jax.lax.scan(lambda c, _: (body(c), None), c, None, length=n)[0])
    jax.block_until_ready(run(carry))
    best = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(run(carry))
        best.append((time.perf_counter() - t0) / n)
    return float(np.median(best)) * 1e6


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=5000)
    ap.add_argument("--scan", type=int, default=20000)
    ap.add_argument(
        "--singular-values", default="auto,jacobi,gram,svd", help="methods timed for the step"
    )
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()

    robot = jc.load_robot(MODEL)
    m = mujoco.MjModel.from_xml_path(str(MODEL))
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tcp")
    results = _common.Results(args.json, xla_flags=os.environ.get("XLA_FLAGS", ""))
    rows = results.data["records"]
    for dtype in (jnp.float64, jnp.float32):
        name = jnp.dtype(dtype).name
        params = jc.ControllerParams.paper("operator", dtype=dtype)
        q0 = jnp.asarray(robot.q_home, dtype)
        inputs = jc.ControllerInputs.create(q0, h_ext=jnp.asarray([5.0, 0, 0, 0, 0, 0], dtype))
        for method in args.singular_values.split(","):
            config = jc.ControllerConfig(singular_values=method)
            state = jc.init(robot, params, q0, config)
            t = per_call(jc.step, (robot, params, state, inputs, config), args.calls)

            def body(c, config=config):
                s, q = c
                s, out = jc.step(robot, params, s, inputs._replace(q=q), config)
                return s, q + out.qdot * config.ts

            scan = per_scan_step(body, (state, q0), args.scan)
            results.add(
                dict(
                    what=f"step ({method})",
                    singular_values=method,
                    dtype=name,
                    median_us=float(np.median(t)),
                    p99_us=float(np.percentile(t, 99)),
                    scan_us=scan,
                )
            )

        fk = jax.jit(jc.kinematics.forward)
        t = per_call(fk, (robot, q0), args.calls)
        scan = per_scan_step(
            lambda q: q + 1e-6 * jnp.sum(jc.kinematics.forward(robot, q).J, 0), q0, args.scan
        )
        results.add(
            dict(
                what="kinematics (jaxcollab)",
                dtype=name,
                median_us=float(np.median(t)),
                p99_us=float(np.percentile(t, 99)),
                scan_us=scan,
            )
        )

        mx = jax.tree.map(
            lambda x: (
                x.astype(dtype)
                if hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jnp.floating)
                else x
            ),
            mjx.put_model(m),
        )
        dx = jax.tree.map(
            lambda x: (
                x.astype(dtype)
                if hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jnp.floating)
                else x
            ),
            mjx.make_data(mx),
        )

        def mjx_jac(qpos):
            d = mjx.com_pos(mx, mjx.kinematics(mx, dx.replace(qpos=qpos)))
            jp, jr = mjx.jac(mx, d, d.site_xpos[site], m.site_bodyid[site])
            return jnp.concatenate([jp, jr], axis=1)

        qpos = dx.qpos
        f = jax.jit(mjx_jac)
        t = per_call(f, (qpos,), args.calls)
        scan = per_scan_step(
            lambda q: (q + 1e-6 * jnp.sum(mjx_jac(q), 1)).astype(q.dtype), qpos, args.scan // 10
        )
        results.add(
            dict(
                what="kinematics (mjx)",
                dtype=name,
                median_us=float(np.median(t)),
                p99_us=float(np.percentile(t, 99)),
                scan_us=scan,
            )
        )

    results.done()
    print(f"# {results.data['machine']}; XLA_FLAGS={os.environ.get('XLA_FLAGS')}")
    print(f"{'what':<24} {'dtype':<8} {'median [µs]':>12} {'p99 [µs]':>10} {'in scan [µs]':>13}")
    for r in rows:
        print(
            f"{r['what']:<24} {r['dtype']:<8} {r['median_us']:12.1f} {r['p99_us']:10.1f} {r['scan_us']:13.2f}"
        )


if __name__ == "__main__":
    main()
