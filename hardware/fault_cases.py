"""The faults the last round's issue measured, replayed: each command step over the
acceleration bound, each displacement over what the layer allows (docs/safety.md).

Against ``jaxcollab robot-sim`` (the real loop over UDP, every command the robot
received recorded) and through the compiled step on a kinematic plant. Prints one line
per case with the issue's figure before and the ratio now; ``--json FILE`` writes them.

    python hardware/fault_cases.py [--json cases.json]
"""

import argparse
import json
import logging
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
# Watchdog bounds for a busy machine: robot-sim's packets can come 50 ms late, and a
# stop latched by the load itself (no resume follows it here) would hide the case.
WATCH = dict(stale_after=0.2, overrun_after=0.1, spin=2e-4)


def robot_sim(duration, faults="", operator="", timeout=0.1, folder=None):
    record = Path(folder) / f"robot{time.monotonic_ns()}.npz"
    cmd = [sys.executable, "-m", "jaxcollab.cli", "robot-sim", "--port", "0"]
    cmd += ["--duration", str(duration), "--faults", faults, "--operator", operator]
    cmd += ["--cmd-timeout", str(timeout), "--record", str(record)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    host, port = proc.stdout.readline().split()[-1].rsplit(":", 1)
    return proc, (host, int(port)), record


def against_robot(step, duration, faults="", operator="", timeout=0.1, wrap=None):
    """The loop for ``duration`` s against robot-sim; (robot's report, its record, loop Record)."""
    from jaxcollab.realtime import loop
    from jaxcollab.realtime.bridge import UdpBridge

    with tempfile.TemporaryDirectory() as folder:
        proc, address, record = robot_sim(duration + 0.6, faults, operator, timeout, folder)
        bridge = UdpBridge(address, step.robot.nj, stale_after=WATCH["stale_after"])
        cfg = loop.LoopConfig(robot_timeout=timeout, **WATCH)
        try:
            rec = loop.run(bridge, wrap(step) if wrap else step, duration=duration, config=cfg)
        finally:
            bridge.close()
        out, _ = proc.communicate(timeout=60)
        return json.loads(out.strip().splitlines()[-1]), dict(np.load(record)), rec


def worst_step(step, received):
    """The largest change of a command received from what the robot applied before it."""
    from jaxcollab import safety

    on = received["applied"]  # the others: held at zero after the robot's timeout
    cmd = received["command"][on]
    before = np.vstack([np.zeros(cmd.shape[1]), cmd[:-1]])
    before[received["after_timeout"][on]] = 0
    bound = np.asarray(safety.step_max(step.robot, step.safety, 1e-3))
    ratio = (np.abs(cmd - before) / bound).max(axis=1)
    return float(ratio.max()), int(np.sum(ratio > 1 + 1e-6))


class Stalls:
    """The compiled step, made to stall ``extra`` seconds every ``every`` calls."""

    def __init__(self, step, every=300, extra=0.03):
        self.step, self.every, self.extra, self.calls = step, every, extra, 0

    def __getattr__(self, name):
        return getattr(self.step, name)

    def __call__(self, x):
        self.calls += 1
        if self.calls % self.every == 0:
            time.sleep(self.extra)
        return self.step(x)


PULL = "0:0:0:0;1.0:0:0:0;2.5:0.15:0.05:0;4:0.15:0.05:0"  # the hand pulls from 1 s on


def kinematic(step, n, h=None, ref=None, spike=None, q_jump=None):
    """The compiled step on a kinematic plant; (commands, outputs, TCP world positions)."""
    import jax

    from jaxcollab import kinematics
    from jaxcollab.realtime import compiled_step

    robot = step.robot
    pose = jax.jit(lambda q, qb: kinematics.tcp_pose_world(robot, q, qb)[0])
    step.start(robot.q_home)
    rng = np.random.default_rng(0)
    q, qb, x, cmds, ys, ps = np.asarray(robot.q_home, float), np.zeros(3), None, [], [], []
    bias = np.array([0.8, -0.5, 1.2, 0.02, -0.03, 0.01])
    for k in range(n):
        hk = (np.zeros(6) if h is None else h[k]) + bias + rng.normal(0, 0.02, 6) * 0.1
        if spike and k in spike:
            hk = spike[k]
        qm = q.copy()
        if q_jump and k == q_jump:
            qm[0] += 1.0
        x = compiled_step.pack_inputs(robot, qm, h_ext=hk, q_base=qb, dt=1e-3, out=x,
                                      xdot_ref_tool=None if ref is None else ref[k])  # fmt: skip
        y = step(x)
        ys.append(y.copy())
        cmds.append(y[:10].copy())
        ps.append(np.asarray(pose(q, qb)))
        q = q + y[:7] * 1e-3
        c, s = np.cos(qb[2]), np.sin(qb[2])
        qb = qb + np.r_[c * y[7] - s * y[8], s * y[7] + c * y[8], y[9]] * 1e-3
    return np.array(cmds), np.array(ys), np.array(ps)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxcollab as jc
    from jaxcollab import kinematics, safety, sensing
    from jaxcollab.realtime import compiled_step

    robot = jc.load_robot("mobile_lwr4")
    params = jc.ControllerParams.paper("operator")
    config = jc.ControllerConfig.paper("operator", axis_distance="ray", object_limits=True)
    state = jc.init(robot, params, robot.q_home, config)
    step = compiled_step.CompiledStep(robot, params, state, config)
    auto = compiled_step.CompiledStep(
        robot,
        params,
        state,
        config,
        safety=safety.SafetyParams.create(float, robot, manual_reset=0.0),
    )
    bound = np.asarray(safety.step_max(robot, step.safety, 1e-3))
    cases = {}
    logging.getLogger("jaxcollab.realtime.loop").setLevel(logging.ERROR)

    def report(name, before, now, note=""):
        cases[name] = {"issue": before, "now": now, "note": note}
        print(f"{name:<44} issue: {before:<28} now: {now}  {note}", flush=True)

    # Against the loopback robot, every command it received.
    _, rec, _ = against_robot(auto, 2.6, operator=PULL)
    worst, n = worst_step(auto, rec)
    report("end of --duration mid-push", "9.9x the bound", f"{worst:.3f}x ({n} over)")
    _, rec, _ = against_robot(auto, 4.0, "restart_at=2.2", PULL)
    worst, n = worst_step(auto, rec)
    report("robot restart mid-push", "10.0x", f"{worst:.3f}x ({n} over)")
    from jaxcollab.realtime.loopback import SENSOR_BIAS

    learnt = np.asarray(auto.safety_state.sensor.h_bias)[:3] - np.asarray(SENSOR_BIAS)[:3]
    report("re-tare after the restart, the hand pulling", "14.3 N learnt",
           f"bias off the sensor's by {np.linalg.norm(learnt):.3f} N")  # fmt: skip
    _, rec, loop_rec = against_robot(auto, 6.0, "", PULL, 0.02, lambda s: Stalls(s, 300, 0.03))
    worst, n = worst_step(auto, rec)
    stalls, held = int(np.sum(loop_rec.fault == 7)), int(np.sum(~rec["applied"]))
    report("loop stalls of 30 ms (robot timeout 20 ms)", "16.5x, 54 times in 14 s, no fault",
           f"{worst:.3f}x ({n} over; {stalls} stall faults, {held} commands held back)")  # fmt: skip
    tcp = jax.jit(jax.vmap(lambda q, qb: kinematics.tcp_pose_world(robot, q, qb)[0]))
    rob, rec, _ = against_robot(step, 5.0, "push=0:2.0:20", "0:0:0:0")
    p = np.asarray(tcp(rec["q"], rec["q_base"]))
    after = np.linalg.norm(p[-1] - p[np.searchsorted(rec["t"], 2.3)])
    sent = np.abs(rec["command"]).max()
    report("tare under a 20 N hand", "learnt; the arm drove 618 mm after the release",
           f"largest command sent {sent:.3g} (the TCP moved {1e3 * after:.1f} mm after the "
           "release: the simulated servos yielding to the hand's spring)")  # fmt: skip
    # The hand from 2 s on, the spike at 3 s: a busy machine's slow start leaves the tare
    # its time (a tare the hand interrupts is refused, and the arm would not be moving).
    late = "0:0:0:0;2.0:0:0:0;3.5:0.15:0.05:0;5:0.15:0.05:0"
    # 20 ms of it: robot-sim running late sends one packet for several ticks, and a 5 ms
    # window could fall between two packets (no spike sent at all).
    rob, rec, _ = against_robot(step, 5.0, "spike=3.0:3.02", late)
    p = np.asarray(tcp(rec["q"], rec["q_base"]))
    i = np.searchsorted(rec["t"], 3.0)
    v = np.linalg.norm(p[i] - p[i - 5]) / max(rec["t"][i] - rec["t"][i - 5], 1e-6)
    t_stop = np.max(np.abs(rec["command"][i]) / bound) * 1e-3
    zero = i + int(np.argmax(~np.abs(rec["command"][i:]).any(axis=1)))  # the stop's end
    travel = np.linalg.norm(np.diff(p[i : zero + 1], axis=0), axis=1).sum()
    # What the commands alone move (the robot's servos lag them and yield to the hand).
    c = rec["command"][i : zero + 1]
    yaw = rec["q_base"][i][2]
    R = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    qc = rec["q"][i] + np.cumsum(c[:, :7], axis=0) * 1e-3
    qbc = rec["q_base"][i] + np.cumsum(np.c_[c[:, 7:9] @ R.T, c[:, 9]], axis=0) * 1e-3
    pc = np.vstack([p[i], np.asarray(tcp(qc, qbc))])
    commanded = np.linalg.norm(np.diff(pc, axis=0), axis=1).sum()
    rest = int(np.sum(np.abs(rec["command"][rec["t"] > 3.5]).max(axis=1) > 0))
    report("1e100 N for 20 ms mid-push", "5 ms: no fault; 0.72 m at the cap",
           f"TCP travel while stopping {1e3 * travel:.2f} mm (of the commands "
           f"{1e3 * commanded:.2f} mm), stop distance {1e3 * v * t_stop / 2:.2f} mm; "
           f"{rest} nonzero commands after 0.5 s; {len(rob['injected']['spike'])} spiked "
           "packets")  # fmt: skip
    rob, rec, loop_rec = against_robot(
        step, 5.0, "stamp_future=1.5,release=1.8:2.6,resume_at=2.2", PULL
    )
    late = loop_rec.fault[loop_rec.start > 2.5]
    report("one stamp 0.5 s in the future", "locked out for good",
           f"{int(np.sum(late == 1))} stale ticks after 1 s; moving again: {bool(np.abs(rec['command'][rec['t'] > 3]).max() > 1e-3)}")  # fmt: skip
    rob, rec, _ = against_robot(step, 4.0, "nan_wrench=1.8:1.85", PULL)
    after = np.abs(rec["command"][rec["t"] > 2.4]).max(initial=0)
    report(
        "resume by itself after a stop", "50 ms after every stop", f"max command after: {after:.3g}"
    )

    # Through the compiled step on a kinematic plant.
    q = np.asarray(robot.q_home, float).copy()
    q[5] = float(robot.q_hi[5]) - 0.02
    cmd = np.zeros(10)
    cmd[5] = 0.8  # toward the limit, on no braking curve
    lo, hi = safety.joint_velocity_bounds(q, robot.q_lo, robot.q_hi, robot.limited, 5.0, 1e-3)
    c = np.clip(cmd[:7], lo, hi)  # the last command inside the bound
    cmd[:7] = c
    out = np.asarray(
        safety.limit_commands(
            robot, step.safety, cmd, q, np.full(7, 0.8), np.zeros(3), False, 1e-3, 5.0
        )
    )
    report(
        "joint bound, one constructed tick", "18.4x", f"{np.max(np.abs(out - cmd) / bound):.3f}x"
    )
    n = 8000
    ref = (
        np.tile([0, 0, 0, 0.8, 0.3, 0], (n, 1)) * np.clip((np.arange(n) - 300) / 300, 0, 1)[:, None]
    )
    cmds, _, _ = kinematic(step, n, ref=ref)
    r = np.abs(np.diff(np.vstack([np.zeros(10), cmds]), axis=0)) / bound
    report("near joint 6's limit, 8 s closed loop", "94 ticks over, worst 9.9x",
           f"{int(np.sum(r.max(axis=1) > 1 + 1e-6))} over, worst {r.max():.3f}x")  # fmt: skip
    h = np.zeros((2000, 6))
    h[:, 0] = 40 * np.clip((np.arange(2000) - 300) / 100, 0, 1)
    for newtons, before in ((1e4, "3.8 mm"), (1e6, "11.8 mm")):
        spike = {1000: np.r_[newtons, newtons, newtons, 0, 0, 0]}
        cmds, _, ps = kinematic(step, 2000, h=h, spike=spike)
        v = np.linalg.norm(ps[1000] - ps[999]) / 1e-3
        t_stop = np.max(np.abs(cmds[999]) / bound) * 1e-3
        travel = np.linalg.norm(np.diff(ps[1000:], axis=0), axis=1).sum()
        report(f"one sample of {newtons:g} N (compiled step)", f"moved the TCP {before}",
               f"a stop: TCP travel {1e3 * travel:.2f} mm, stop distance "
               f"{1e3 * v * t_stop / 2:.2f} mm")  # fmt: skip
    _, ys, _ = kinematic(step, 1500, h=h[:1500], q_jump=1000)
    bits = int(ys[1000, 18])
    report("1 rad jump of q in one sample", "accepted silently",
           "fault: " + ", ".join(n for i, n in enumerate(sensing.CHECKS) if bits >> i & 1))  # fmt: skip
    # The TCP cap with the base: the arm slowed by its joint bound, the base not.
    q = np.asarray(robot.q_home, float).copy()
    q[1] = float(robot.q_hi[1]) - 0.01
    pts = safety.point_jacobians(robot, step.safety, q)
    cmd = np.zeros(10)
    for _ in range(600):
        cmd = np.asarray(
            safety.limit_commands(
                robot, step.safety, cmd, q, np.full(7, 1.0), np.r_[0.5, 0.3, 0.0], False, 1e-3, 5.0
            )
        )
    v, _ = safety.point_speeds(pts, cmd)
    report(
        "TCP speed with the base, at a joint bound", "0.39 m/s", f"{float(v[0]):.3f} m/s (cap 0.25)"
    )
    if args.json:
        args.json.write_text(json.dumps(cases, indent=2) + "\n")


if __name__ == "__main__":
    main()
