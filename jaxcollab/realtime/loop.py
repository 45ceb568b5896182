"""The 1 kHz hardware loop: read the robot, one compiled step, command; with a watchdog.

Each tick starts on a monotonic-clock deadline (sleep, then spin), reads the newest
measurement, runs :class:`jaxcollab.realtime.compiled_step.CompiledStep`, clamps the commands to the
robot's velocity limits and sends them. The watchdog sends zero velocity to arm and
base instead, and logs one line when the condition starts (at most one a second per condition), if

- ``stale``: no valid measurement read for more than ``stale_after`` [s] (the robot
  stopped sending, or only corrupt packets arrive), or none yet;
- ``nonfinite``: the measurement holds a NaN or an infinity;
- ``overrun``: the step computed for longer than ``overrun_after`` [s] (its late
  command is dropped);
- ``not_ok``: the step itself refused its inputs (``ok = 0``).

Every tick is recorded (start, period, computation time, lateness, fault, measurement
seq, commands); :func:`summary` and :func:`plot` report them.
"""

import dataclasses
import gc
import json
import logging
import signal
import threading
import time

import numpy as np

from jaxcollab.realtime import compiled_step
from jaxcollab.realtime.bridge import RobotInterface, UdpBridge

log = logging.getLogger(__name__)

FAULTS = ("none", "stale", "nonfinite", "overrun", "not_ok")


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """Timing of the loop and its watchdog [s]."""

    period: float = 1e-3  # Ts, the paper's controller sample time
    stale_after: float = 5e-3  # a measurement older than this gives zero commands
    overrun_after: float = 0.8e-3  # a step longer than this gives zero commands
    # Busy-wait this long before a deadline (sleep before): a step right after a sleep
    # took 4x longer here (the core idled or ran others), so by default never sleep.
    spin: float = 1e-3
    connect_timeout: float = 30.0  # wait this long for the robot's first measurement


@dataclasses.dataclass
class Record:
    """Per-tick arrays (first ``n`` entries valid); times in seconds from the start."""

    start: np.ndarray  # when the tick began
    late: np.ndarray  # start - its deadline
    age: np.ndarray  # start - when the measurement used was read (inf: none yet)
    compute: np.ndarray  # time in the compiled step (0 where not called)
    busy: np.ndarray  # read + step + send
    fault: np.ndarray  # index into FAULTS
    seq: np.ndarray  # seq of the measurement used (-1: none)
    command: np.ndarray  # (n, nj + 3) qdot, xdot_base as sent
    n: int = 0
    skipped: int = 0  # deadlines passed without a tick (after an overrun)
    period: float = 1e-3

    @classmethod
    def empty(cls, n, n_cmd, period):
        z = lambda *s: np.zeros(s)
        i = lambda: np.full(n, -1, np.int64)
        return cls(z(n), z(n), z(n), z(n), z(n), i(), i(), z(n, n_cmd), period=period)

    def trim(self):
        """The valid part, as a new record."""
        arrays = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        cut = {k: v[: self.n] for k, v in arrays.items() if isinstance(v, np.ndarray)}
        return Record(**(arrays | cut))


def wait_until(deadline: float, spin: float):
    """Sleep until ``spin`` before ``deadline`` (time.monotonic), then busy-wait."""
    remaining = deadline - time.monotonic() - spin
    if remaining > 0:
        time.sleep(remaining)
    while time.monotonic() < deadline:
        pass


def clamp(qdot, xdot_base, qdot_max, base_max):
    """Last line of defence: each command inside ± its velocity limit."""
    return np.clip(qdot, -qdot_max, qdot_max), np.clip(xdot_base, -base_max, base_max)


class SignalStop:
    """Set by SIGINT/SIGTERM (main thread only) or by ``stop()``."""

    def __init__(self):
        self.flag, self.old = False, {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self.old[s] = signal.signal(s, lambda *_: self.stop())
        return self

    def stop(self):
        self.flag = True

    def __exit__(self, *exc):
        for s, h in self.old.items():
            signal.signal(s, h)


def run(
    robot_io: RobotInterface,
    step: compiled_step.CompiledStep,
    *,
    duration: float,
    config=LoopConfig(),
) -> Record:
    """Run the loop for ``duration`` seconds after the robot's first measurement.

    The controller state is restarted at the first measurement's joints (θ* of
    Eq. 17 is the TCP orientation there). Ends early, with zero commands, on
    SIGINT/SIGTERM; always sends zero commands before returning.
    """
    robot, cfg = step.robot, config
    zero_q, zero_b = np.zeros(robot.nj), np.zeros(3)
    give_up = time.monotonic() + cfg.connect_timeout
    while (m := robot_io.read()) is None:  # say hello (zero commands) until the robot answers
        if time.monotonic() > give_up:
            raise TimeoutError(f"no valid measurement from the robot in {cfg.connect_timeout} s")
        robot_io.send(zero_q, zero_b)
        wait_until(time.monotonic() + cfg.period, cfg.spin)
    step.restart(m.q)
    log.info(
        "loop: running %.1f s at %.0f Hz from measurement seq %d", duration, 1 / cfg.period, m.seq
    )
    rec = Record.empty(int(duration / cfg.period) + 1, robot.nj + 3, cfg.period)
    t0 = time.monotonic() + cfg.period
    gc_was_enabled, logged = gc.isenabled(), {}
    gc.collect()
    gc.disable()  # no collector pauses inside the loop (reference counting still frees)
    try:
        _ticks(robot_io, step, rec, t0, duration, cfg, logged)
    finally:  # whatever happened: zero commands, collector back
        for _ in range(3):
            robot_io.send(zero_q, zero_b)
        if gc_was_enabled:
            gc.enable()
    return rec.trim()


def _ticks(robot_io, step, rec, t0, duration, cfg, logged):
    """The ticks themselves, recorded into ``rec``."""
    robot = step.robot
    zero_q, zero_b = np.zeros(robot.nj), np.zeros(3)
    qdot_max, base_max = np.asarray(robot.qdot_max), np.asarray(robot.base_vel_max)
    deadline, fault = t0, 0
    with SignalStop() as stop:
        for k in range(len(rec.start)):
            if stop.flag:
                log.warning("stop requested at t=%.3f s: zero commands", deadline - t0)
                break
            wait_until(deadline, cfg.spin)
            start = time.monotonic()
            m = robot_io.read()
            new, compute = _check(m, start, cfg), 0.0
            if new == 0:
                x = compiled_step.pack_inputs(robot, m.q, h_ext=m.h_ext, q_base=m.q_base)
                t_step = time.monotonic()
                y = step(x)
                compute = time.monotonic() - t_step
                qdot, xdot_base, _, ok = step.split(y)
                new = 3 if compute > cfg.overrun_after else (0 if ok else 4)
            if new:
                qdot, xdot_base = zero_q, zero_b
            else:
                qdot, xdot_base = clamp(qdot, xdot_base, qdot_max, base_max)
            robot_io.send(qdot, xdot_base)
            if new != fault:
                _log_fault(new, fault, start - t0, m, start, robot_io, compute, logged)
                fault = new
            end = time.monotonic()
            rec.start[k], rec.late[k], rec.compute[k] = start - t0, start - deadline, compute
            rec.busy[k], rec.fault[k] = end - start, new
            rec.seq[k], rec.age[k] = (-1, np.inf) if m is None else (m.seq, start - m.received)
            rec.command[k, : robot.nj], rec.command[k, robot.nj :] = qdot, xdot_base
            rec.n = k + 1
            deadline += cfg.period
            if end > deadline:  # behind: drop the deadlines already passed
                missed = int((end - deadline) / cfg.period) + 1
                rec.skipped += missed
                deadline += missed * cfg.period
            if deadline - t0 > duration:
                break


def _check(m, now, cfg):
    """Watchdog on the measurement: 0 (fine), 1 (stale) or 2 (non-finite)."""
    if m is None or now - m.received > cfg.stale_after:
        return 1
    finite = np.isfinite(m.q).all() and np.isfinite(m.h_ext).all() and np.isfinite(m.q_base).all()
    return 0 if finite else 2


def _log_fault(new, old, t, m, now, robot_io, compute, logged):
    """One line per fault kind and second at most (``logged``: kind -> [t, suppressed])."""
    if new == 0:
        log.info("watchdog: %s cleared at t=%.3f s: commands resume", FAULTS[old], t)
        return
    last = logged.setdefault(new, [-np.inf, 0])
    if t - last[0] < 1.0:
        last[1] += 1
        return
    if new == 1:
        why = (
            "no valid measurement yet"
            if m is None
            else f"last valid one {1e3 * (now - m.received):.1f} ms old"
        )
        dropped = getattr(getattr(robot_io, "receiver", None), "dropped", None)
        why += f"; packets dropped so far {dropped}" if dropped else ""
    else:
        why = {
            2: lambda: f"non-finite measurement, seq {m.seq}",
            3: lambda: f"the step took {1e3 * compute:.2f} ms",
            4: lambda: "the step refused its inputs, ok = 0",
        }[new]()
    more = f"; {last[1]} more in the last {t - last[0]:.1f} s" if last[1] else ""
    log.warning(
        "watchdog: %s at t=%.3f s (%s): zero commands to arm and base%s", FAULTS[new], t, why, more
    )
    logged[new] = [t, 0]


def summary(rec: Record) -> dict:
    """Timing and watchdog figures of a run [µs where named so]."""
    T = rec.period
    periods = np.diff(rec.start)
    jitter = np.abs(periods - T) if periods.size else np.zeros(1)
    computed = rec.compute[rec.compute > 0]
    pct = lambda x, p: float(np.percentile(x, p) * 1e6) if x.size else None
    # A missed deadline: a tick whose commands went out after the next tick was due.
    missed = int(np.sum(rec.late + rec.busy > T)) + rec.skipped
    return {
        "ticks": rec.n,
        "duration_s": float(rec.start[-1] + T) if rec.n else 0.0,
        "missed_deadlines": missed,
        "skipped_ticks": rec.skipped,
        "period_mean_us": float(periods.mean() * 1e6) if periods.size else None,
        "period_std_us": float(periods.std() * 1e6) if periods.size else None,
        "period_min_us": float(periods.min() * 1e6) if periods.size else None,
        "period_max_us": float(periods.max() * 1e6) if periods.size else None,
        "jitter_p99_us": pct(jitter, 99),
        "jitter_p999_us": pct(jitter, 99.9),
        "jitter_max_us": float(jitter.max() * 1e6),
        "late_max_us": float(rec.late.max() * 1e6) if rec.n else None,
        "compute_median_us": pct(computed, 50),
        "compute_p99_us": pct(computed, 99),
        "compute_p999_us": pct(computed, 99.9),
        "compute_max_us": float(computed.max() * 1e6) if computed.size else None,
        "busy_max_us": float(rec.busy.max() * 1e6) if rec.n else None,
        "faults": {name: int(np.sum(rec.fault == i)) for i, name in enumerate(FAULTS) if i},
    }


def plot(rec: Record, path):
    """Histograms of the periods and the step's computation times (PNG at ``path``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
    ax[0].hist(np.diff(rec.start) * 1e6, bins=200, log=True)
    ax[0].set_xlabel("period [µs]")
    ax[1].hist(rec.compute[rec.compute > 0] * 1e6, bins=200, log=True)
    ax[1].set_xlabel("compiled step [µs]")
    s = summary(rec)
    fig.suptitle(
        f"{s['ticks']} ticks, {s['missed_deadlines']} missed deadlines, "
        f"period std {s['period_std_us']:.1f} µs"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(args):
    """``jaxcollab run``: the loop against the robot at ``args.robot`` (host:port)."""
    applied = compiled_step.configure_cpu(None if args.core < 0 else args.core)
    import jax

    jax.config.update("jax_enable_x64", args.dtype == "float64")
    import jaxcollab as jc

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    robot = jc.load_robot(args.model)
    params = jc.ControllerParams.paper("operator", dtype=args.dtype)
    config = jc.ControllerConfig.paper("operator", deactivation_start="last")
    state = jc.init(robot, params, robot.q_home, config)
    step = compiled_step.CompiledStep(robot, params, state, config, dtype=args.dtype)
    host, port = args.robot.rsplit(":", 1)
    bridge = UdpBridge((host, int(port)), robot.nj, robot.base.n)
    applied["fifo"] = args.fifo > 0 and compiled_step.fifo(args.fifo)
    # Under SCHED_FIFO, sleep most of each period: a thread spinning 100% of the time is
    # throttled by the kernel (sched_rt_runtime_us: 50 ms stalls every second here).
    cfg = LoopConfig(spin=0.2e-3) if applied["fifo"] else LoopConfig()
    try:
        rec = run(bridge, step, duration=args.duration, config=cfg)
    finally:
        bridge.close()
    report = summary(rec) | {
        "measurements_accepted": bridge.receiver.accepted,
        "measurements_dropped": bridge.receiver.dropped,
        "commands_sent": bridge.seq,
        "dtype": args.dtype,
        **applied,
    }
    print(json.dumps(report), flush=True)
    if args.json:
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    if args.plot:
        plot(rec, args.plot)
    return 0
