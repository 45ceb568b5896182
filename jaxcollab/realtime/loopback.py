"""A loopback robot: the bundled model simulated by MuJoCo C at 1 kHz behind the UDP
protocol, with a scripted operator pushing the TCP (``jaxcollab robot-sim``).

It binds a UDP port, learns the controller's address from the first valid command,
then every millisecond: applies the newest valid command (zero velocity when none
came for ``cmd_timeout``, as a real drive's own watchdog would), applies the
operator's wrench at the TCP, steps the model and sends the state. Operator time
starts at the first command. ``Faults`` (:mod:`jaxcollab.realtime.injection`) spoil the
outgoing state packets and the robot on purpose (for tests and for anyone's driver);
the run ends with a JSON summary.
"""

import json
import secrets
import socket
import time

import mujoco
import numpy as np

from jaxcollab import mjcf, presets
from jaxcollab.realtime import physics, protocol
from jaxcollab.realtime.injection import Faults, due, flip, within
from jaxcollab.realtime.loop import SignalStop, wait_until
from jaxcollab.robot import load_robot

# The operator: a spring-damper hand pulling the TCP toward a target that moves, in
# the world, by (dx, dy, dz) [m] relative to the TCP's start, linear between
# waypoints (t [s], dx, dy, dz); the TCP orientation is held.
OPERATOR = ((0.0, 0, 0, 0), (1.0, 0, 0, 0), (2.5, 0.10, 0.05, 0.0))  # after the tare
GRIP_TIME = 0.2  # after a release the hand's grip comes back over this long [s]
# The wrist sensor: a constant bias (the tare removes it) and white noise, as a real
# F/T sensor (the safety layer refuses a wrench that stays exactly constant).
SENSOR_BIAS = (0.8, -0.5, 1.2, 0.02, -0.03, 0.01)  # [N, N m]
SENSOR_NOISE = (0.05, 0.05, 0.05, 0.002, 0.002, 0.002)  # standard deviations
# After its command timeout the robot holds zero until a command comes within one tick
# of its drives' acceleration limits of zero (10 rad/s^2; 1, 1 m/s^2, 2 rad/s^2): it
# then never jumps, whichever side of the timeout a late command fell on.
REARM = (0.01,) * 7 + (0.001, 0.001, 0.002)


class LoopbackRobot:
    """The simulated robot's state, its socket and its fault injection."""

    def __init__(
        self,
        model_path,
        host="127.0.0.1",
        port=0,
        faults=Faults(),
        cmd_timeout=0.02,
        seed=0,
        operator=OPERATOR,
    ):
        self.robot = load_robot(model_path)
        self.m = mujoco.MjModel.from_xml_path(str(model_path))
        self.at = mjcf.bind(self.m, self.robot, "robot-sim")
        self.d = self.at.reset(self.m, mujoco.MjData(self.m))
        self.arm_qpos, self.base_qpos = self.at.arm_qpos, self.at.base_qpos
        self.site, self.body = self.at.tcp_site, self.at.tcp_body
        self.p0 = self.d.site_xpos[self.site].copy()
        self.R0 = self.d.site_xmat[self.site].reshape(3, 3).copy()
        self.nj, self.faults, self.cmd_timeout = self.robot.nj, faults, cmd_timeout
        self.operator = operator
        self.rng = np.random.default_rng(seed)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)  # ride out stalls
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()
        self.receiver = protocol.Receiver(protocol.COMMAND, self.nj + 3)
        self.peer = None
        self.seq = self.sent_total = self.resume_seq = 0
        self.epoch = secrets.randbits(32)
        self.done = {k: set() for k in ("restart_at", "q_jump", "stamp_future")}
        self.done |= {"resume_at": set(), "clock_step": set()}
        self.clock_offset = 0.0
        self.sent = []  # the last two valid packets (for duplicates and late ones)
        self.frozen = {}  # what a frozen signal stays at
        extra = ("garbage", "nan_wrench", "stamp_lag", "restart", "resume", "spike")
        self.injected = {r: [] for r in protocol.REASONS} | {k: [] for k in extra}
        self.lost = 0  # gaps in the command sequence
        self.timeouts = 0  # ticks with no valid command for cmd_timeout
        self.cmd = np.zeros(self.nj + 3)
        self.cmd_time = -np.inf
        self.last_received = None  # the newest valid command's values
        self.log = []  # per command received: t, values, q, q_base, after a timeout, applied
        self.timed_out = False  # zero applied by the timeout since the last command
        self.stopped = False  # held at rest by the timeout until a command near zero
        self.t_op = 0.0

    def target(self, t):
        """The operator's target position in the world at operator time ``t``."""
        w = np.asarray(self.operator, float)
        return self.p0 + np.array([np.interp(t, w[:, 0], w[:, 1 + i]) for i in range(3)])

    def grip(self, t):
        """The hand's grip in [0, 1]: 0 inside a release window, back over GRIP_TIME."""
        if within(self.faults.release, t):
            return 0.0
        ends = [w[1] for w in self.faults.release if w[1] <= t]
        return float(np.clip((t - max(ends)) / GRIP_TIME, 0, 1)) if ends else 1.0

    def wrench_world(self, t):
        """The hand's [f, tau] on the TCP, world frame."""
        d, s = self.d, self.site
        p, R = d.site_xpos[s], d.site_xmat[s].reshape(3, 3)
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(self.m, d, mujoco.mjtObj.mjOBJ_SITE, s, vel, 0)
        w, v = vel[:3], vel[3:]
        f, tau = physics.hand_wrench(presets.HAND_GAINS, p, R, v, w, self.target(t), self.R0)
        g = self.grip(t)
        f, tau = g * f, g * tau
        push = within(self.faults.push, t)
        if push is not None:
            f = f + np.array([push[2], 0, 0])
        return f, tau

    def receive(self, now):
        """Drain the socket; keep the newest valid command."""
        while True:
            try:
                buf, addr = self.sock.recvfrom(4096)
            except (BlockingIOError, ConnectionRefusedError):
                return
            last, epoch = self.receiver.last_seq, self.receiver.epoch
            p = self.receiver.accept(buf)
            if p is None:
                continue
            if last is not None and p.epoch == epoch:
                self.lost += (p.seq - last - 1) % 2**32
            self.peer = self.peer or addr
            if now - self.cmd_time > self.cmd_timeout:  # it comes after the timeout: stopped
                self._time_out()
            applied = not self.stopped or np.all(np.abs(p.values) <= np.asarray(REARM) * (1 + 1e-9))
            if applied:
                self.cmd, self.stopped = p.values, False
            self.cmd_time, self.last_received = now, p.values
            d = self.d
            q, qb = d.qpos[self.arm_qpos], d.qpos[self.base_qpos]
            self.log.append((self.t_op, *p.values, *q, *qb, self.timed_out, applied))
            self.timed_out = self.timed_out and not applied

    def _time_out(self):
        """No command for cmd_timeout: zero, and held there (re-armed by one near zero)."""
        self.timed_out |= bool(np.any(self.cmd != 0))
        self.stopped |= self.peer is not None
        self.cmd = np.zeros(self.nj + 3)

    def apply(self, t, now):
        """Commands and the operator's wrench into the model; one mj_step. Returns the
        wrench a wrist F/T sensor measures (tool frame, without its bias and noise)."""
        if now - self.cmd_time > self.cmd_timeout:
            self.timeouts += self.peer is not None
            self._time_out()
        cmd = np.zeros(self.nj + 3) if within(self.faults.ignore_commands, t) else self.cmd
        d = self.d
        d.ctrl[self.at.arm_act] = cmd[: self.nj]
        d.ctrl[self.at.base_act] = physics.base_twist_world(d.qpos[self.base_qpos], cmd[self.nj :])
        f, tau = self.wrench_world(t) if self.peer is not None else (np.zeros(3), np.zeros(3))
        d.xfrc_applied[:] = 0
        d.xfrc_applied[self.body] = physics.wrench_at_com(
            f, tau, d.site_xpos[self.site], d.xipos[self.body]
        )
        mujoco.mj_step(self.m, d)
        R = d.site_xmat[self.site].reshape(3, 3)
        return np.concatenate([R.T @ f, R.T @ tau])

    def send(self, t, h_tool):
        """One state packet to the controller, spoiled as ``faults`` say."""
        fl = self.faults
        if self.peer is None or (fl.silent_after is not None and t >= fl.silent_after):
            return
        straggler = None
        if due(fl.restart_at, t, self.done["restart_at"]):
            straggler = self.sent[-1] if self.sent else None
            self.epoch, self.seq, self.sent = secrets.randbits(32), 0, []
            self.resume_seq = 0
            self.injected["restart"].append(1)
        self.seq += 1
        self.sent_total += 1
        h = h_tool + np.asarray(SENSOR_BIAS) + self.rng.normal(0, SENSOR_NOISE)
        q = self.d.qpos[self.arm_qpos].copy()
        for kind, value in (("wrench_frozen", h), ("q_frozen", q)):
            if within(getattr(fl, kind), t):
                value[:] = self.frozen.setdefault(kind, value.copy())
            else:
                self.frozen.pop(kind, None)
        if within(fl.nan_wrench, t):
            h = np.full(6, np.nan)
            self.injected["nan_wrench"].append(self.seq)
        sat = within(fl.saturate, t)
        if sat is not None:
            h[0] = sat[2] if len(sat) > 2 else 250.0
        spike = within(fl.spike, t)
        if spike is not None:
            h[:3] = spike[2] if len(spike) > 2 else 1e100
            self.injected["spike"].append(self.seq)
        for e in due(fl.q_jump, t, self.done["q_jump"]):
            q[0] += e[1] if len(e) > 1 else 1.0
        values = np.concatenate([q, self.d.qpos[self.base_qpos], h])
        ack = self.receiver.last_seq or 0
        stamp = self.stamp()
        if within(fl.stamp_lag, t):
            stamp -= 0.1
            self.injected["stamp_lag"].append(self.seq)
        for e in due(fl.stamp_future, t, self.done["stamp_future"]):
            stamp += e[1] if len(e) > 1 else 0.5
        flags = protocol.STOPPED if self.stopped else 0
        buf = protocol.encode(protocol.STATE, self.epoch, self.seq, ack, stamp, values, flags)
        kind = None
        if within(fl.garbage, t):
            kind = "garbage"
        elif fl.corrupt_every and self.seq % fl.corrupt_every == 0 and len(self.sent) == 2:
            kind = protocol.REASONS[(self.seq // fl.corrupt_every) % 4]  # not old_epoch
        if kind in ("garbage", "corrupt"):
            out = [flip(buf, self.seq)]
        elif kind == "truncated":
            out = [buf[: len(buf) // 2]]
        elif kind == "duplicate":
            out = [buf, buf]
        elif kind == "late":
            out = [buf, self.sent[0]]  # an older valid packet after a newer one
        else:
            out = [buf]
        if straggler is not None:
            kind, out = "old_epoch", [*out, straggler]
        if kind is not None:
            self.injected[kind].append(self.seq)
        if kind in (None, "duplicate", "late"):
            self.sent = [*self.sent[-1:], buf]
        for _ in due(fl.resume_at, t, self.done["resume_at"]):
            self.resume_seq += 1
            out.append(
                protocol.encode(protocol.RESUME, self.epoch, self.resume_seq, ack, stamp, ())
            )
            self.injected["resume"].append(self.seq)
        for b in out:
            self.sock.sendto(b, self.peer)

    def stamp(self):
        """The robot's clock: ours, run ``clock_drift`` ppm fast, plus its jumps."""
        now = time.monotonic()
        for e in due(self.faults.clock_step, self.t_op, self.done["clock_step"]):
            self.clock_offset += e[1]
        return now * (1 + 1e-6 * self.faults.clock_drift) + self.clock_offset

    def serve(self, duration, connect_timeout=60.0, period=1e-3):
        """Run until ``duration`` seconds after the first command (or a signal)."""
        start = time.monotonic()
        self.t_op, t_first = 0.0, None
        deadline, overruns = start, 0
        with SignalStop() as stop:
            while not stop.flag:
                deadline += period
                wait_until(deadline, 2e-4)
                now = time.monotonic()
                behind = min(int((now - deadline) / period), 100)  # whole periods late
                if behind:
                    overruns += 1
                    deadline += behind * period
                self.receive(now)
                if self.peer is None:
                    if now - start > connect_timeout:
                        raise TimeoutError(f"no controller in {connect_timeout} s")
                    mujoco.mj_step(self.m, self.d)  # standing still
                    continue
                t_first = t_first if t_first is not None else now
                self.t_op = now - t_first
                if self.t_op > duration:
                    break
                for _ in range(behind):  # the physics keeps to the clock
                    self.apply(self.t_op, now)
                self.send(self.t_op, self.apply(self.t_op, now))
        return self.report(self.t_op, overruns)

    def record(self):
        """Every command received, in order: arrays t (operator time), command, q and
        q_base (the robot's when it came), after_timeout (the robot had applied zero by
        its timeout since the command it last applied), applied (False: held at zero
        after a timeout, the command too far from zero to re-arm)."""
        a = np.array(self.log, float).reshape(-1, 1 + 2 * self.nj + 8)
        nj = self.nj
        return {
            "t": a[:, 0],
            "command": a[:, 1 : 4 + nj],
            "q": a[:, 4 + nj : 4 + 2 * nj],
            "q_base": a[:, 4 + 2 * nj : 7 + 2 * nj],
            "after_timeout": a[:, -2] != 0,
            "applied": a[:, -1] != 0,
        }

    def report(self, t_op, overruns):
        """What happened, as a dict (JSON-serializable)."""
        p = self.d.site_xpos[self.site]
        goal = self.target(np.inf) - self.p0
        return {
            "operator_time_s": t_op,
            "operator_done": bool(t_op >= self.operator[-1][0]),
            "tcp_error_m": float(np.linalg.norm(p - self.target(t_op))),
            "tcp_moved_m": (p - self.p0).tolist(),
            "operator_goal_m": goal.tolist(),
            "base_pose": self.d.qpos[self.base_qpos].tolist(),
            "state_sent": self.seq,  # in the current epoch
            "state_sent_total": self.sent_total,
            "epoch": self.epoch,
            "commands_accepted": self.receiver.accepted,
            "commands_dropped": self.receiver.dropped,
            "commands_lost": self.lost,
            "last_command": None if self.last_received is None else self.last_received.tolist(),
            "command_timeouts": self.timeouts,
            "sim_overruns": overruns,
            "injected": self.injected,
        }


def parse_operator(text: str):
    """Waypoints ``"T:DX:DY:DZ;..."`` (from the TCP's start [s, m]); "" for OPERATOR."""
    if not text:
        return OPERATOR
    return tuple(tuple(float(v) for v in w.split(":")) for w in text.split(";"))


def main(args):
    """``jaxcollab robot-sim``: serve, print the address first and a JSON summary last."""
    sim = LoopbackRobot(
        args.model,
        args.host,
        args.port,
        Faults.parse(args.faults),
        cmd_timeout=args.cmd_timeout,
        seed=args.seed,
        operator=parse_operator(args.operator),
    )
    print(f"robot-sim listening on {sim.address[0]}:{sim.address[1]}", flush=True)
    report = sim.serve(args.duration)
    if args.record:
        np.savez(args.record, **sim.record())
    text = json.dumps(report)
    if args.summary:
        args.summary.write_text(text + "\n")
    print(text, flush=True)
    return 0
