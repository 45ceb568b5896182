"""The 1 kHz hardware loop: read the robot, one compiled step, command; with a watchdog.

Each tick starts on a monotonic-clock deadline (sleep, then spin), reads the newest
measurement, runs :class:`jaxcollab.realtime.compiled_step.CompiledStep` (the
controller and the safety layer, ``docs/safety.md``), clamps the commands to the
robot's velocity limits and sends them. The watchdog tells the step of a fault, and
the safety layer brings the commands to zero at its deceleration (a category-2 stop,
never a velocity step), holds them there until the fault has been clear for
``clear_time`` and ramps back; it logs one line when the condition starts (at most one
a second per condition), if

- ``stale``: the measurement is older than ``stale_after`` [s], judged on the robot's
  own timestamps (:class:`jaxcollab.realtime.protocol.ClockMap`): the robot stopped
  sending, only corrupt packets arrive, or its packets waited in a queue;
- ``nonfinite``: the measurement holds a NaN or an infinity;
- ``overrun``: the step computed for longer than ``overrun_after`` [s] (its command,
  within the acceleration bound, is sent late; the next tick starts the stop);
- ``not_ok``: the step itself refused its inputs (``ok = 0``);
- ``restart``: the robot restarted (a new epoch): the controller and the safety layer
  restart at its joints (tare, hold, ramp).

Inside the loop the garbage collector is frozen and off, memory is locked where the
process may (:func:`lock_memory`, by ``jaxcollab run``), the input vector is reused (no
per-tick arrays beyond the packets' own), and the step is run once on a scratch state
before each deadline while time remains (``LoopConfig.warm_before``), so its caches are
warm when the tick comes.

Every tick is recorded (start, period, computation time, lateness, fault, measurement
seq, commands); :func:`summary` and :func:`plot` report them.
"""

import dataclasses
import gc
import json
import logging
import os
import signal
import threading
import time

import numpy as np

from jaxcollab.realtime import compiled_step
from jaxcollab.realtime.bridge import RobotInterface, UdpBridge
from jaxcollab.realtime.record import FAULTS, Record, plot, summary

log = logging.getLogger(__name__)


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
    stop_timeout: float = 2.0  # on SIGINT/SIGTERM, decelerate for at most this long
    freeze_gc: bool = True  # gc.freeze() and gc.disable() during the loop
    # While at least this long [s] remains before a deadline, run the step once on a
    # scratch state (CompiledStep.warm) to keep its caches warm; None: never.
    warm_before: float | None = 0.4e-3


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


def lock_memory() -> bool:
    """``mlockall(MCL_CURRENT | MCL_FUTURE)``: no page of this process is swapped out
    or faulted in mid-loop. False where not permitted (RLIMIT_MEMLOCK, no CAP_IPC_LOCK)."""
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
        return libc.mlockall(3) == 0  # MCL_CURRENT | MCL_FUTURE
    except (OSError, AttributeError):
        return False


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
    Eq. 17 is the TCP orientation there). On SIGINT/SIGTERM, ends once the safety layer
    has brought the commands to zero (at most ``stop_timeout``); always sends zero
    commands before returning.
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
    if cfg.freeze_gc:
        gc.collect()
        gc.freeze()  # what exists now is never scanned again
        gc.disable()  # no collector pauses inside the loop (reference counting still frees)
    try:
        _ticks(robot_io, step, rec, t0, duration, cfg, logged, m.epoch)
    finally:  # whatever happened: zero commands, collector back
        for _ in range(3):
            robot_io.send(zero_q, zero_b)
        if cfg.freeze_gc:
            gc.unfreeze()
            if gc_was_enabled:
                gc.enable()
    return rec.trim()


def _ticks(robot_io, step, rec, t0, duration, cfg, logged, epoch):
    """The ticks themselves, recorded into ``rec``."""
    robot = step.robot
    nj, nb = robot.nj, robot.base.n
    layer = getattr(step, "safety", None) is not None
    warm = cfg.warm_before is not None and hasattr(step, "warm")
    qdot_max, base_max = np.asarray(robot.qdot_max), np.asarray(robot.base_vel_max)
    x = np.zeros(step.shape)  # reused every tick
    qdot, xdot_base = np.zeros(nj), np.zeros(3)
    deadline, fault, pending, stopping = t0, 0, 0, None
    with SignalStop() as stop:
        for k in range(len(rec.start)):
            if stop.flag and stopping is None:
                log.warning("stop requested at t=%.3f s: commands to zero", deadline - t0)
                stopping = deadline
            if stopping is not None and (
                not (layer and (qdot.any() or xdot_base.any()))
                or deadline - stopping > cfg.stop_timeout
            ):
                break
            if warm and deadline - time.monotonic() > cfg.warm_before:
                step.warm(x)
            wait_until(deadline, cfg.spin)
            start = time.monotonic()
            m = robot_io.read()
            new = 6 if stopping is not None else (_check(m, start, cfg) or pending)
            if new == 0 and m.epoch != epoch:
                step.restart(m.q)
                epoch, new = m.epoch, 5
            if m is not None:
                x[:nj], x[nj : nj + 6], x[nj + 18 : nj + 18 + nb] = m.q, m.h_ext, m.q_base
            x[-1] = new
            t_step = time.monotonic()
            y = step(x)
            compute = time.monotonic() - t_step
            ok, held = y[nj + 9] != 0, layer and y[nj + 10] != 0
            new = new or (0 if ok else 4)
            pending = 3 if compute > cfg.overrun_after else 0
            new = new or pending
            if layer:  # the layer's commands: decelerating on faults, never a step
                np.clip(y[:nj], -qdot_max, qdot_max, out=qdot)
                np.clip(y[nj : nj + 3], -base_max, base_max, out=xdot_base)
            elif new:
                qdot[:], xdot_base[:] = 0, 0
            else:
                np.clip(y[:nj], -qdot_max, qdot_max, out=qdot)
                np.clip(y[nj : nj + 3], -base_max, base_max, out=xdot_base)
            robot_io.send(qdot, xdot_base)
            if new != fault:
                _log_fault(new, fault, start - t0, m, start, robot_io, compute, logged)
                fault = new
            end = time.monotonic()
            rec.start[k], rec.late[k], rec.compute[k] = start - t0, start - deadline, compute
            rec.busy[k], rec.fault[k], rec.held[k] = end - start, new, held
            rec.seq[k], rec.age[k] = (-1, np.inf) if m is None else (m.seq, start - m.sent)
            rec.command[k, :nj], rec.command[k, nj:] = qdot, xdot_base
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
    if m is None or now - m.sent > cfg.stale_after:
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
            else f"last valid one sent {1e3 * (now - m.sent):.1f} ms ago"
        )
        dropped = getattr(getattr(robot_io, "receiver", None), "dropped", None)
        why += f"; packets dropped so far {dropped}" if dropped else ""
    else:
        why = {
            2: lambda: f"non-finite measurement, seq {m.seq}",
            3: lambda: f"the step took {1e3 * compute:.2f} ms",
            4: lambda: "the step refused its inputs, ok = 0",
            5: lambda: f"the robot restarted (epoch {m.epoch}): controller restarted",
            6: lambda: "stop requested",
        }[new]()
    more = f"; {last[1]} more in the last {t - last[0]:.1f} s" if last[1] else ""
    log.warning(
        "watchdog: %s at t=%.3f s (%s): commands to zero (category-2 stop)%s",
        FAULTS[new],
        t,
        why,
        more,
    )
    logged[new] = [t, 0]


def default_core() -> int:
    """The core ``jaxcollab run`` pins to by default: the last one this process may use
    (the robot driver or simulator then has the others)."""
    return max(os.sched_getaffinity(0))


def main(args):
    """``jaxcollab run``: the loop against the robot at ``args.robot`` (host:port).

    Defaults to the configuration measured best on this machine (docs/realtime.md):
    pinned to :func:`default_core`, spinning between ticks (no SCHED_FIFO), collector
    frozen, memory locked where permitted; the hardware safety layer on and the ``ray``
    distance rule (docs/safety.md). Logs what it applied, and prints it in the summary.
    """
    core = default_core() if args.core is None else (None if args.core < 0 else args.core)
    applied = compiled_step.configure_cpu(core)
    import jax

    jax.config.update("jax_enable_x64", args.dtype == "float64")
    import jaxcollab as jc
    from jaxcollab import safety

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    robot = jc.load_robot(args.model)
    # The one default deactivation rule ("real", docs/method.md §7, as the tuner and the
    # experiments) and the distance rule that does not lock for far objects ("ray",
    # as the tuner); docs/decisions.md.
    config = jc.ControllerConfig.paper("operator", axis_distance="ray", object_limits=True)
    if getattr(args, "params", None) is not None:
        params = jc.ControllerParams.load(args.params, dtype=args.dtype, config=config)
    else:
        params = jc.ControllerParams.paper("operator", dtype=args.dtype)
    state = jc.init(robot, params, robot.q_home, config)
    layer = None
    if not getattr(args, "no_safety", False):
        layer = safety.SafetyParams.create(args.dtype, v_tcp_max=args.v_tcp_max)
    step = compiled_step.CompiledStep(robot, params, state, config, args.dtype, safety=layer)
    host, port = args.robot.rsplit(":", 1)
    bridge = UdpBridge((host, int(port)), robot.nj, robot.base.n)
    applied["fifo"] = args.fifo > 0 and compiled_step.fifo(args.fifo)
    applied["mlockall"] = lock_memory()
    applied["safety_layer"] = layer is not None
    applied["v_tcp_max"] = None if layer is None else float(layer.v_tcp_max)
    applied["axis_distance"] = config.axis_distance
    # Under SCHED_FIFO, sleep most of each period: a thread spinning 100% of the time is
    # throttled by the kernel (sched_rt_runtime_us: 50 ms stalls every second here).
    cfg = LoopConfig(spin=0.2e-3) if applied["fifo"] else LoopConfig()
    applied["spin_s"] = cfg.spin
    log.info("applied: %s", json.dumps({k: v for k, v in applied.items() if k != "xla_flags"}))
    try:
        rec = run(bridge, step, duration=args.duration, config=cfg)
    finally:
        bridge.close()
    report = summary(rec) | {
        "measurements_accepted": bridge.receiver.accepted,
        "measurements_dropped": bridge.receiver.dropped,
        "robot_restarts": bridge.receiver.restarts,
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
