"""Command line: ``jaxcollab demo`` runs a short closed-loop demo on the bundled robot."""

import argparse
import sys
import time
from pathlib import Path

from jaxcollab import models
from jaxcollab.errors import UsageError

_MODEL_HELP = f"a bundled model ({', '.join(models.ROBOTS)}) or an MJCF file"


def _model(text):
    return models.resolve(text)


def _params(args, experiment, config, dtype=None):
    """``--params FILE`` over the preset, or None; says which values the file set."""
    if getattr(args, "params", None) is None:
        return None
    from jaxcollab.params import ControllerParams, read

    params = ControllerParams.load(args.params, experiment=experiment, dtype=dtype, config=config)
    values, _ = read(args.params)
    print(f"params: {args.params} sets {', '.join(values)} over the {experiment!r} preset")
    return params


def _demo(args):
    import jax
    import numpy as np

    import jaxcollab as jc
    from jaxcollab.sim import operators

    robot = jc.load_robot(args.model)
    config = jc.ControllerConfig.paper("operator")
    params = _params(args, "operator", config) or jc.ControllerParams.paper("operator")
    n = int(args.duration / config.ts)
    t = np.arange(n) * config.ts
    # Sec. IV-A's profile: extend along +x of the base (into the arm's singularity and
    # low manipulability), then retract; deactivation hands the motion back to the arm.
    scenario = operators.twist_profile(
        n, config.ts, speed=args.speed, t_start=0.0, t_reverse=args.duration / 2
    )
    rollout = jc.sim.make_rollout(robot, config)  # the kinematic plant
    start = time.perf_counter()
    traj = jax.block_until_ready(rollout(params, scenario, robot.q_home, np.zeros(3)))
    wall = time.perf_counter() - start
    out = traj.out
    d = out.diag
    m = d.measure("manipulability", "m")
    print(
        f"jaxcollab demo: {n} samples of {config.ts * 1e3:g} ms on {robot.nj}-joint arm "
        f"'{args.model.stem}', constraints {config.names}, {wall:.2f} s (with compile)"
    )
    print(
        f"{'t [s]':>6} {'sigma_m':>8} {'m':>7} {'a_vx':>6} {'vx':>7} {'v_arm_x':>8} {'v_base_x':>9}"
    )
    for i in range(0, n, max(1, n // 24)):
        print(
            f"{t[i]:6.2f} {float(d.sigma_m[i]):8.4f} {float(m[i]):7.4f} {float(out.a[i, 0]):6.3f} "
            f"{float(d.xdot[i, 0]):7.3f} {float(d.xdot_arm[i, 0]):8.3f} {float(out.xdot_base[i, 0]):9.3f}"
        )
    moving = np.abs(np.asarray(out.xdot_base[:, 0])) > 1e-9
    if moving.any():
        print(
            f"base starts at t = {t[moving.argmax()]:.3f} s (a constraint activated); "
            f"largest base speed {np.abs(np.asarray(out.xdot_base[:, 0])).max():.3f} m/s"
        )
    if args.out:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        args.out.mkdir(parents=True, exist_ok=True)
        fig, ax = plt.subplots(3, 1, sharex=True, figsize=(7, 7))
        ax[0].plot(t, d.sigma_m, label="sigma_m")
        ax[0].plot(t, m, label="m")
        ax[0].axhline(float(params.dls.eps), ls="--", c="C0", lw=0.8, label="eps")
        ax[0].axhline(float(params.manipulability.m_th), ls="--", c="C1", lw=0.8, label="m_th")
        ax[0].legend(loc="upper right")
        for k, c in enumerate(config.names):
            ax[1].plot(t, d.a_each[:, k, 0], label=f"a_{c[:4]},vx")
        ax[1].plot(t, out.a[:, 0], "k", lw=1.5, label="a_vx (merged)")
        ax[1].set_ylim(-0.05, 1.05)
        ax[1].legend(loc="lower left", fontsize=8)
        ax[2].plot(t, d.xdot[:, 0], label="vx")
        ax[2].plot(t, d.xdot_arm[:, 0], label="v_arm,x")
        ax[2].plot(t, out.xdot_base[:, 0], label="v_base,x")
        ax[2].set_xlabel("time [s]")
        ax[2].set_ylabel("m/s")
        ax[2].legend(loc="lower left")
        fig.tight_layout()
        fig.savefig(args.out / "demo.png", dpi=100)
        print(f"wrote {args.out / 'demo.png'}")
    return 0


def _experiment(args):
    from jaxcollab import presets
    from jaxcollab.studies import experiments

    names = presets.NAMES if args.name == "all" else (args.name,)
    plant = experiments.make_plant(args.plant)  # --plant mapped once: one plant for every run
    for name in names:
        start = time.perf_counter()
        rule = args.deactivation_start or presets.get(name).deactivation_start
        params = _params(
            args, name, experiments.ControllerConfig.paper(name, deactivation_start=rule)
        )
        kw = dict(plant=plant, params=params)
        result = experiments.run(name, deactivation_start=args.deactivation_start, **kw)
        other = experiments.extension_for(result, **kw)
        summary = experiments.save(result, args.out, other)
        if args.video:
            from jaxcollab.tools import video

            try:
                print(f"wrote {video.save_experiment(result, args.out / f'{name}.mp4')}")
            except video.RendererUnavailable as e:
                print(f"jaxcollab: no video: {e}", file=sys.stderr)
                return 3
        fmt = lambda x: "-" if x is None else f"{x:.3f} s"
        found = ", ".join(
            f"{k} {fmt(v)} (paper {summary['paper_instants'][k]:g} s)"
            for k, v in summary["instants"].items()
        )
        print(
            f"{name:>15} ({summary['plant']}, {summary['deactivation_start']!r}): activation "
            f"{fmt(summary['t_activation'])}, deactivation {fmt(summary['t_deactivation_start'])}"
            f"{'; ' + found if found else ''}; {time.perf_counter() - start:.1f} s -> "
            f"{args.out / name}.png/.npz/.json"
        )
    return 0


def _sweep(args):
    from jaxcollab.studies import study_file, sweep

    sweep.distributed(args.coordinator, args.num_processes, args.process_id)
    cfg = study_file.override(study_file.load(args.config), args.set)
    study_file.use_dtype(cfg)
    path, meta, plots = study_file.run_sweep(cfg, args.out)
    best = ", ".join(f"{k}={v:.4g}" for k, v in meta["best"].items())
    print(
        f"sweep: {meta['points']} points x {meta['rollouts'] // meta['points']} scenarios "
        f"in {meta['seconds']:.1f} s; best {best}"
    )
    for p in [path, *plots]:
        print(f"wrote {p}")
    return 0


def _tune(args):
    from jaxcollab.studies import study_file, sweep

    sweep.distributed(args.coordinator, args.num_processes, args.process_id)
    cfg = study_file.override(study_file.load(args.config), args.set)
    study_file.use_dtype(cfg)
    out, summary = study_file.run_tune(cfg, args.out)
    best = ", ".join(f"{k}={v:.4g}" for k, v in summary["best_params"].items())
    print(
        f"tune: best loss {summary['best_loss']:.5g} ({best}) after {summary['rollouts']} "
        f"rollouts in {summary['seconds']:.1f} s"
    )
    print(study_file.evaluation_table(summary))
    print(f"wrote {out}.params.json, .summary.json, .history.npz, .png")
    return 0


def _analyze(args):
    import json

    from jaxcollab import ControllerParams
    from jaxcollab.studies import analysis, study_file

    cfg = study_file.override(study_file.load(args.config), args.set)
    study_file.use_dtype(cfg)
    prob = study_file.problem(cfg)
    params = prob.params
    if args.params is not None:
        params = ControllerParams.load(
            args.params, experiment="operator", dtype=prob.local.dtype, config=prob.config
        )
    result = analysis.sensitivity(prob, params)
    shown = analysis.default_metrics(prob)
    at = args.params or "the study's values"
    print(
        f"p d metric / d p at {at}, mean of {prob.n_scenarios} scenarios "
        "(jacfwd through the closed loop):"
    )
    print(analysis.table(result, shown))
    out = str(args.out or cfg.get("tune", {}).get("out", "results/study") + ".analysis")
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    doc = {"at": str(args.params or "study"), "scenarios": prob.n_scenarios, **result}
    Path(out + ".json").write_text(json.dumps(doc, indent=2) + "\n")
    analysis.heatmap(out + ".png", result, shown)
    print(f"wrote {out}.json, {out}.png")
    return 0


def _viewer(args):
    from jaxcollab import ControllerConfig
    from jaxcollab.tools import viewer

    try:
        config = ControllerConfig.paper("operator")
        params = _params(args, "operator", config)
        viewer.run(args.model, duration=args.duration, params=params, config=config)
    except viewer.NoDisplay as e:
        print(f"jaxcollab viewer: {e}", file=sys.stderr)
        return 2
    return 0


def main(argv=None):
    parser = argparse.ArgumentParser(prog="jaxcollab", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="closed-loop demo of the controller (kinematic plant)")
    demo.add_argument("--model", type=_model, default=models.DEFAULT, help=_MODEL_HELP)
    demo.add_argument("--duration", type=float, default=16.0, help="[s]")
    demo.add_argument("--speed", type=float, default=0.1, help="reference speed along +x [m/s]")
    demo.add_argument("--out", type=Path, default=Path("results"), help="folder for demo.png")
    exp = sub.add_parser("experiment", help="reproduce the paper's experiments (Sec. IV)")
    from jaxcollab import presets

    exp.add_argument("name", choices=[*presets.NAMES, "all"])
    exp.add_argument("--out", type=Path, default=Path("results"))
    exp.add_argument(
        "--plant",
        default="kinematic",
        metavar="NAME",
        help="the simulated robot: kinematic (the default: the commands integrated) or mjx "
        "(MuJoCo MJX physics)",
    )
    exp.add_argument(
        "--deactivation-start",
        choices=["real", "last"],
        default=None,
        help="where an Eq. (21) ramp starts: a_r (docs/method.md §7, the default) or the "
        "last output (an extension); docs/experiments.md",
    )
    exp.add_argument(
        "--video", action="store_true", help="also render DIR/NAME.mp4 offscreen (EGL/OSMesa)"
    )
    for name, run_help in (
        ("sweep", "batched parameter sweep from a TOML study config (tuning/mth_dth.toml)"),
        ("tune", "gradient tuning with optax from a TOML study config"),
    ):
        p = sub.add_parser(name, help=run_help)
        p.add_argument("config", type=Path)
        p.add_argument("--out", type=Path, default=None, help="overrides the config's out")
        p.add_argument(
            "--set",
            action="append",
            default=[],
            metavar="SECTION.KEY=VALUE",
            help="override a config value (TOML), e.g. --set problem.scenarios=1024",
        )
        p.add_argument(
            "--coordinator",
            default=None,
            metavar="HOST:PORT",
            help="jax.distributed coordinator (or JAX_COORDINATOR_ADDRESS); see docs/tuning.md",
        )
        p.add_argument("--num-processes", type=int, default=None, help="(or JAX_NUM_PROCESSES)")
        p.add_argument("--process-id", type=int, default=None, help="(or JAX_PROCESS_ID)")
    an = sub.add_parser(
        "analyze", help="sensitivity of every metric to every parameter (jacfwd) at a point"
    )
    an.add_argument("config", type=Path, help="a study config (tuning/mth_dth.toml)")
    an.add_argument(
        "--params", type=Path, default=None, metavar="FILE", help="the point (default: the study's)"
    )
    an.add_argument(
        "--out",
        type=Path,
        default=None,
        help="writes OUT.json and OUT.png (default: the tune out + .analysis)",
    )
    an.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    sim = sub.add_parser("robot-sim", help="loopback robot: MuJoCo C at 1 kHz over UDP")
    sim.add_argument("--model", type=_model, default=models.DEFAULT, help=_MODEL_HELP)
    sim.add_argument("--host", default="127.0.0.1")
    sim.add_argument("--port", type=int, default=0, help="UDP port (0: any free one)")
    sim.add_argument("--duration", type=float, default=60.0, help="after the first command [s]")
    sim.add_argument("--faults", default="", help="e.g. corrupt_every=40,silent_after=2.5")
    sim.add_argument("--summary", type=Path, help="also write the JSON summary here")
    sim.add_argument(
        "--cmd-timeout",
        type=float,
        default=0.02,
        help="apply zero velocity after this long without a valid command [s]",
    )
    sim.add_argument(
        "--record",
        type=Path,
        help="write every command received here (NPZ: t, command, q, q_base, after_timeout)",
    )
    sim.add_argument("--seed", type=int, default=0, help="the simulated sensor's noise")
    sim.add_argument(
        "--operator",
        default="",
        metavar="T:DX:DY:DZ;...",
        help="the hand's target path from the TCP's start [s, m] (default: a 0.1 m pull)",
    )
    run = sub.add_parser("run", help="the 1 kHz control loop against a robot over UDP")
    run.add_argument("--robot", default="127.0.0.1:5005", help="the robot's HOST:PORT")
    run.add_argument("--model", type=_model, default=models.DEFAULT, help=_MODEL_HELP)
    run.add_argument("--duration", type=float, default=60.0, help="[s]")
    run.add_argument("--dtype", choices=["float64", "float32"], default="float64")
    run.add_argument(
        "--core", type=int, default=None, help="pin to this CPU core (default: the last; -1: none)"
    )
    run.add_argument(
        "--fifo",
        type=int,
        default=0,
        help="SCHED_FIFO priority (0, the default: spin, measured best)",
    )
    run.add_argument(
        "--v-tcp-max",
        type=float,
        default=None,
        help="TCP speed cap [m/s] (default 0.25 or --safety's; docs/safety.md)",
    )
    run.add_argument(
        "--reset",
        choices=["manual", "auto"],
        default="manual",
        help="after a protective stop: 'manual' (the default, for hand guiding: the hand "
        "released, then a resume message) or 'auto' (once the fault has been clear 50 ms; "
        "only where the risk assessment allows it); docs/safety.md",
    )
    run.add_argument(
        "--safety",
        type=Path,
        metavar="FILE",
        help="safety parameters (JSON: SafetyParams fields, e.g. wrench_range, tool_points; "
        "docs/safety.md) over the defaults",
    )
    run.add_argument(
        "--robot-timeout",
        type=float,
        default=0.02,
        help="the robot's own command timeout [s]: after a stall this long the commands "
        "restart from zero (hardware/README.md)",
    )
    run.add_argument(
        "--stale-after",
        type=float,
        default=5e-3,
        help="the watchdog: a measurement older than this stops the arm [s]",
    )
    run.add_argument(
        "--overrun-after",
        type=float,
        default=0.8e-3,
        help="the watchdog: a step longer than this stops the arm [s]",
    )
    run.add_argument("--json", type=Path, help="write the timing summary here")
    run.add_argument("--plot", type=Path, help="write timing histograms (PNG) here")
    view = sub.add_parser(
        "viewer", help="push the simulated robot with the mouse (MuJoCo viewer, 1 kHz control)"
    )
    view.add_argument("--model", type=_model, default=models.DEFAULT, help=_MODEL_HELP)
    view.add_argument("--duration", type=float, default=None, help="[s] (default: until closed)")
    for p in (demo, exp, run, view):
        p.add_argument(
            "--params",
            type=Path,
            default=None,
            metavar="FILE",
            help="controller parameters (JSON, e.g. jaxcollab tune's params.json) over the "
            "preset; warns if they were chosen under other rules",
        )
    demo.set_defaults(func=_demo)
    exp.set_defaults(func=_experiment)
    sub.choices["sweep"].set_defaults(func=_sweep)
    sub.choices["tune"].set_defaults(func=_tune)
    an.set_defaults(func=_analyze)
    sim.set_defaults(func=lambda args: _realtime("loopback", args))
    run.set_defaults(func=lambda args: _realtime("loop", args))
    view.set_defaults(func=_viewer)
    for p in sub.choices.values():
        p.add_argument(
            "--debug", action="store_true", help="on a usage error, show the traceback too"
        )
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except UsageError as e:
        if args.debug:
            raise
        # One line: FILE: KEY: what is wrong; what is allowed (docs/usage.md).
        parser.exit(2, f"jaxcollab: error: {'; '.join(str(e).splitlines())}\n")


def _realtime(module, args):
    from jaxcollab.realtime import loop, loopback

    return {"loopback": loopback, "loop": loop}[module].main(args)


if __name__ == "__main__":
    sys.exit(main())
