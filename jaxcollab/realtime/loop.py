"""The 1 kHz hardware loop: read the robot, one compiled step, command; with a watchdog.

Each tick starts on a monotonic-clock deadline (sleep, then spin), reads the newest
measurement, runs :class:`jaxcollab.realtime.compiled_step.CompiledStep` (the
controller inside the safety layer, ``docs/safety.md``) and sends its commands. The
watchdog tells the step of a fault, and the layer brings the commands to zero at its
deceleration (a category-2 stop, never a velocity step) and latches the stop until a
deliberate reset (``resume``); the watchdog's codes (``hardware.WATCHDOG``):

- ``stale``: the measurement is older than ``stale_after`` [s], judged on the robot's
  own timestamps (:class:`jaxcollab.realtime.protocol.ClockMap`): the robot stopped
  sending, only corrupt packets arrive, or its packets waited in a queue;
- ``clock``: the robot's stamp is ahead of the clock map (a stamp in the future);
- ``nonfinite``: the measurement holds a NaN or an infinity;
- ``overrun``: the step computed for longer than ``overrun_after`` [s] (its command,
  within the acceleration bound, is sent late; the next tick starts the stop);
- ``not_ok``: the step itself refused its inputs (``ok = 0``);
- ``restart``: the robot restarted (a new epoch): the controller restarts at its
  joints, the layer ramps down from its last command and re-tares;
- ``stall``: nothing was sent for longer than ``robot_timeout`` (the loop itself
  stalled), or the robot says its timeout holds it stopped (the state's ``STOPPED``
  flag): the robot has stopped by itself, so the layer's commands restart from zero;
- ``stop``: SIGINT/SIGTERM or the end of ``duration``: the loop ends once the commands
  are zero. On an exception the loop ramps the last command down itself (in NumPy, at
  the layer's bound) before it lets the exception go.

The step's own checks (implausible measurements, the tare, the latch and the resume:
``docs/safety.md``) are logged by :mod:`jaxcollab.realtime.record` as they change.
Inside the loop the garbage collector is frozen and off, memory is locked where the
process may (:func:`lock_memory`, by ``jaxcollab run``), the input vector is reused,
and the step is run once on a scratch state before each deadline while time remains
(``LoopConfig.warm_before``), so its caches are warm when the tick comes.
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

from jaxcollab.errors import InvalidConfig, InvalidSafetyParams, read_file
from jaxcollab.hardware import STALL, WATCHDOG
from jaxcollab.realtime import compiled_step
from jaxcollab.realtime.bridge import RobotInterface, UdpBridge
from jaxcollab.realtime.record import Events, Record, plot, summary

log = logging.getLogger(__name__)
STALE, NONFINITE, OVERRUN, NOT_OK, RESTART, STOP, CLOCK = (
    WATCHDOG.index(k)
    for k in ("stale", "nonfinite", "overrun", "not_ok", "restart", "stop", "clock")
)


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """Timing of the loop and its watchdog [s]."""

    period: float = 1e-3  # Ts, the paper's controller sample time
    stale_after: float = 5e-3  # a measurement older than this stops the arm
    overrun_after: float = 0.8e-3  # a step longer than this stops the arm
    # The robot's own command timeout: after this long without a command it has
    # stopped by itself (hardware/README.md), so the commands restart from zero.
    robot_timeout: float = 20e-3
    # Busy-wait this long before a deadline (sleep before): a step right after a sleep
    # took 4x longer here (the core idled or ran others), so by default never sleep.
    spin: float = 1e-3
    connect_timeout: float = 30.0  # wait this long for the robot's first measurement
    stop_timeout: float = 2.0  # at a stop or the end, decelerate in the step this long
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


class _Sent:
    """The last command sent and when (the stall check and the last-resort ramp)."""

    def __init__(self, n):
        self.cmd, self.time = np.zeros(n), time.monotonic()


def ramp_down(robot_io, cmd, step, period):
    """Send ``cmd`` decelerated to zero by at most ``step`` per axis and period, one
    scale for all (the category-2 stop, without the compiled step); then zero."""
    cmd = np.array(cmd, float)
    while np.any(cmd != 0):
        cmd = cmd - cmd / max(1.0, float(np.max(np.abs(cmd) / step)))
        cmd[np.abs(cmd) < 1e-12] = 0
        time.sleep(period)
        robot_io.send(cmd[: len(cmd) - 3], cmd[len(cmd) - 3 :])


def run(
    robot_io: RobotInterface,
    step: compiled_step.CompiledStep,
    *,
    duration: float,
    config=LoopConfig(),
) -> Record:
    """Run the loop for ``duration`` seconds after the robot's first measurement, then
    stop as for SIGINT/SIGTERM: once the safety layer has brought the commands to zero
    (at most ``stop_timeout``). The controller and the layer start afresh at the first
    measurement's joints (θ* of Eq. 17 is the TCP orientation there). Whatever ends
    the loop, the commands come down within the acceleration bound before it returns.
    """
    robot, cfg = step.robot, config
    nj = robot.nj
    sent = _Sent(nj + 3)
    give_up = time.monotonic() + cfg.connect_timeout
    while (m := robot_io.read()) is None:  # say hello (zero commands) until the robot answers
        if time.monotonic() > give_up:
            raise TimeoutError(f"no valid measurement from the robot in {cfg.connect_timeout} s")
        robot_io.send(np.zeros(nj), np.zeros(3))
        sent.time = time.monotonic()
        wait_until(time.monotonic() + cfg.period, cfg.spin)
    (step.start if hasattr(step, "start") else step.restart)(m.q)
    log.info(
        "loop: running %.1f s at %.0f Hz from measurement seq %d", duration, 1 / cfg.period, m.seq
    )
    n = int((duration + cfg.stop_timeout) / cfg.period) + 2
    rec = Record.empty(n, nj + 3, cfg.period)
    t0 = time.monotonic() + cfg.period
    gc_was_enabled = gc.isenabled()
    if cfg.freeze_gc:
        gc.collect()
        gc.freeze()  # what exists now is never scanned again
        gc.disable()  # no collector pauses inside the loop (reference counting still frees)
    try:
        robot_io.send(np.zeros(nj), np.zeros(3))  # the robot's timeout runs from here
        sent.time = time.monotonic()
        _ticks(robot_io, step, rec, t0, duration, cfg, m, sent)
    finally:  # whatever happened: down to zero within the bound, collector back
        sp = getattr(step, "safety", None)
        if sp is not None and np.any(sent.cmd != 0):
            bound = np.r_[np.broadcast_to(np.asarray(sp.qddot_max, float), nj), sp.base_acc_max]
            log.warning("loop: ended with the arm moving: ramping the last command down")
            ramp_down(robot_io, sent.cmd, bound * cfg.period, cfg.period)
        for _ in range(3):
            robot_io.send(np.zeros(nj), np.zeros(3))
        if cfg.freeze_gc:
            gc.unfreeze()
            if gc_was_enabled:
                gc.enable()
    return rec.trim()


def _ticks(robot_io, step, rec, t0, duration, cfg, m, sent):
    """The ticks themselves, recorded into ``rec``; ``m``: the first measurement."""
    robot = step.robot
    nj, nb = robot.nj, robot.base.n
    layer = getattr(step, "safety", None) is not None
    warm = cfg.warm_before is not None and hasattr(step, "warm")
    qdot_max, base_max = np.asarray(robot.qdot_max), np.asarray(robot.base_vel_max)
    take_resume = getattr(robot_io, "take_resume", None)
    events = Events(robot_io, step if layer else None)
    x = np.zeros(step.shape)  # reused every tick
    qdot, xdot_base = np.zeros(nj), np.zeros(3)
    deadline, pending, stopping, epoch, last = t0, 0, None, m.epoch, m
    with SignalStop() as stop:
        for k in range(len(rec.start)):
            if stopping is None and (stop.flag or deadline - t0 >= duration):
                why = "stop requested" if stop.flag else "end of the run"
                log.warning(
                    "%s at t=%.3f s: commands to zero (category-2 stop)", why, deadline - t0
                )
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
            stalled, pending = pending == STALL, 0 if pending == STALL else pending
            code = _check(m, start, cfg) or pending
            dt = 0.0
            if m is not None and m.epoch == last.epoch and m.seq != last.seq:
                dt = min(max(m.stamp - last.stamp, 0.0), 1.0)
            if code == 0 and m.epoch != epoch:
                step.restart(m.q)
                epoch, code = m.epoch, RESTART
            if stopping is not None:
                code = STOP
            if stalled or robot_stopped(start, sent, cfg) or getattr(m, "stopped", False):
                code = STALL  # the robot has stopped by itself: restart from zero
            if m is not None:
                x[:nj], x[nj : nj + 6], x[nj + 18 : nj + 18 + nb] = m.q, m.h_ext, m.q_base
                last = m
            x[-3:] = code, dt, bool(take_resume and take_resume())
            t_step = time.monotonic()
            y = step(x)
            compute = time.monotonic() - t_step
            ok, held = y[nj + 9] != 0, layer and y[nj + 10] != 0
            code = code or (0 if ok else NOT_OK)
            pending = OVERRUN if compute > cfg.overrun_after else 0
            if robot_stopped(time.monotonic(), sent, cfg):
                # The step itself stalled past the robot's timeout: the robot has stopped,
                # so zero (what it does) goes out, and the next tick restarts from zero.
                qdot[:], xdot_base[:], pending = 0, 0, STALL  # (first of every code)
            elif layer:  # the layer's commands: decelerating on faults, never a step
                np.clip(y[:nj], -qdot_max, qdot_max, out=qdot)
                np.clip(y[nj : nj + 3], -base_max, base_max, out=xdot_base)
            elif code:
                qdot[:], xdot_base[:] = 0, 0
            else:
                np.clip(y[:nj], -qdot_max, qdot_max, out=qdot)
                np.clip(y[nj : nj + 3], -base_max, base_max, out=xdot_base)
            code = code or pending
            robot_io.send(qdot, xdot_base)
            sent.time = end = time.monotonic()
            sent.cmd[:nj], sent.cmd[nj:] = qdot, xdot_base
            events.tick(start, start - t0, code, m, y, compute, x[-1])
            rec.start[k], rec.late[k], rec.compute[k] = start - t0, start - deadline, compute
            rec.busy[k], rec.fault[k], rec.held[k] = end - start, code, held
            rec.checks[k], rec.latched[k] = (y[nj + 11], y[nj + 13]) if layer else (0, 0)
            rec.seq[k], rec.age[k] = (-1, np.inf) if m is None else (m.seq, start - m.sent)
            rec.command[k, :nj], rec.command[k, nj:] = qdot, xdot_base
            rec.n = k + 1
            deadline += cfg.period
            if end > deadline:  # behind: drop the deadlines already passed
                missed = int((end - deadline) / cfg.period) + 1
                rec.skipped += missed
                deadline += missed * cfg.period


def robot_stopped(now, sent, cfg) -> bool:
    """Nothing sent for longer than the robot's command timeout: it has stopped."""
    return now - sent.time > cfg.robot_timeout


def _check(m, now, cfg):
    """Watchdog on the measurement: 0 (fine), stale, clock (a future stamp) or nonfinite."""
    if m is None:
        return STALE
    if getattr(m, "clock", "ok") == "future":
        return CLOCK
    if now - m.sent > cfg.stale_after:
        return STALE
    finite = np.isfinite(m.q).all() and np.isfinite(m.h_ext).all() and np.isfinite(m.q_base).all()
    return 0 if finite else NONFINITE


def default_core() -> int:
    """The core ``jaxcollab run`` pins to by default: the last one this process may use
    (the robot driver or simulator then has the others)."""
    return max(os.sched_getaffinity(0))


def _safety_params(args, robot, safety):
    """The safety layer's limits: ``--safety FILE`` (JSON), ``--reset``, ``--v-tcp-max``."""
    path, options = getattr(args, "safety", None), {}
    if path is not None:
        options = read_file(path, json.loads, "JSON", "the safety limits", InvalidSafetyParams)
        if not isinstance(options, dict):
            raise InvalidSafetyParams(f"{path}: must hold a JSON object {{name: value}}")
    options |= {"manual_reset": float(args.reset == "manual")}
    if args.v_tcp_max is not None:
        options["v_tcp_max"] = args.v_tcp_max
    try:
        return safety.SafetyParams.create(args.dtype, robot, **options)
    except InvalidSafetyParams as e:
        raise InvalidSafetyParams(f"{path or '--v-tcp-max'}: {e}") from None


def main(args):
    """``jaxcollab run``: the loop against the robot at ``args.robot`` (host:port).

    Defaults to the configuration measured best on this machine (docs/realtime.md):
    pinned to :func:`default_core`, spinning between ticks (no SCHED_FIFO), collector
    frozen, memory locked where permitted; the hardware safety layer always on, the
    object bound on, the ``ray`` distance rule (docs/safety.md). Logs what it applied,
    and prints it in the summary.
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
    # experiments), the distance rule that does not lock for far objects ("ray", as the
    # tuner; docs/decisions.md) and the object bound (docs/safety.md).
    config = jc.ControllerConfig.paper("operator", axis_distance="ray", object_limits=True)
    if getattr(args, "params", None) is not None:
        params = jc.ControllerParams.load(args.params, dtype=args.dtype, config=config)
        log.info("params: %s sets %s", args.params, ", ".join(jc.params.read(args.params)[0]))
    else:
        params = jc.ControllerParams.paper("operator", dtype=args.dtype)
    state = jc.init(robot, params, robot.q_home, config)
    layer = _safety_params(args, robot, safety)
    step = compiled_step.CompiledStep(robot, params, state, config, args.dtype, safety=layer)
    host, port = args.robot.rsplit(":", 1)
    bridge = UdpBridge((host, int(port)), robot.nj, robot.base.n, stale_after=args.stale_after)
    applied["fifo"] = args.fifo > 0 and compiled_step.fifo(args.fifo)
    applied["mlockall"] = lock_memory()
    applied["safety_layer"] = True
    applied["v_tcp_max"] = float(layer.v_tcp_max)
    applied["reset"] = args.reset
    applied["safety"] = None if getattr(args, "safety", None) is None else str(args.safety)
    applied["axis_distance"] = config.axis_distance
    applied["object_limits"] = config.object_limits
    applied["params"] = None if getattr(args, "params", None) is None else str(args.params)
    applied["params_values"] = {k: np.asarray(v).tolist() for k, v in params.flat().items()}
    # Under SCHED_FIFO, sleep most of each period: a thread spinning 100% of the time is
    # throttled by the kernel (sched_rt_runtime_us: 50 ms stalls every second here).
    cfg = LoopConfig(spin=0.2e-3) if applied["fifo"] else LoopConfig()
    cfg = dataclasses.replace(
        cfg,
        robot_timeout=args.robot_timeout,
        stale_after=args.stale_after,
        overrun_after=args.overrun_after,
    )
    if cfg.period != config.ts:  # the controller's Ts is the loop's period (Eqs. 18, 21)
        raise InvalidConfig(
            f"the loop's period {cfg.period} s differs from the controller's ts {config.ts} s"
        )
    applied["spin_s"], applied["robot_timeout_s"] = cfg.spin, cfg.robot_timeout
    applied["stale_after_s"], applied["overrun_after_s"] = cfg.stale_after, cfg.overrun_after
    log.info("applied: %s", json.dumps({k: v for k, v in applied.items() if k != "xla_flags"}))
    try:
        rec = run(bridge, step, duration=args.duration, config=cfg)
    finally:
        bridge.close()
    report = summary(rec) | {
        "measurements_accepted": bridge.receiver.accepted,
        "measurements_dropped": bridge.receiver.dropped,
        "robot_restarts": bridge.receiver.restarts,
        "resumes_received": bridge.resumes,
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
