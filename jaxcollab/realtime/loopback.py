"""A loopback robot: the bundled model simulated by MuJoCo C at 1 kHz behind the UDP
protocol, with a scripted operator pushing the TCP (``jaxcollab robot-sim``).

It binds a UDP port, learns the controller's address from the first valid command,
then every millisecond: applies the newest valid command (zero velocity when none
came for ``cmd_timeout``, as a real drive's own watchdog would), applies the
operator's wrench at the TCP, steps the model and sends the state. Operator time
starts at the first command. ``Faults`` spoil the outgoing state packets on purpose
(for tests and for anyone's driver); the run ends with a JSON summary.
"""

import dataclasses
import json
import secrets
import socket
import time

import mujoco
import numpy as np

from jaxcollab.realtime import protocol
from jaxcollab.realtime.loop import SignalStop, wait_until
from jaxcollab.robot import load_robot

# The operator: a spring-damper hand pulling the TCP toward a target that moves, in
# the world, by (dx, dy, dz) [m] relative to the TCP's start, linear between
# waypoints (t [s], dx, dy, dz); the TCP orientation is held.
OPERATOR = ((0.0, 0, 0, 0), (0.3, 0, 0, 0), (1.8, 0.10, 0.05, 0.0))
HAND = dict(stiffness=150.0, damping=20.0, rot_stiffness=10.0, rot_damping=1.0)


@dataclasses.dataclass(frozen=True)
class Faults:
    """Deliberate damage to the state packets; times from the first command [s]."""

    corrupt_every: int = 0  # every Nth packet: in turn bit-flipped, truncated, dup., late
    nan_wrench: tuple[float, float] | None = None  # send a NaN wrench in this window
    garbage: tuple[float, float] | None = None  # every packet corrupt in this window
    silent_after: float | None = None  # stop sending state from then on
    restart_at: float | None = None  # restart then: a new epoch, seq from 1 (an old
    # epoch's packet is replayed right after, as a straggler)
    stamp_lag: tuple[float, float] | None = None  # stamps 0.1 s old in this window

    @classmethod
    def parse(cls, text: str) -> "Faults":
        """From ``"corrupt_every=40,nan_wrench=1.0:1.2,garbage=1.6:1.8,silent_after=2.4"``
        (also ``restart_at=T`` and ``stamp_lag=T0:T1``)."""
        kw = {}
        for item in filter(None, text.split(",")):
            name, _, value = item.partition("=")
            if name not in {f.name for f in dataclasses.fields(cls)}:
                raise ValueError(
                    f"unknown fault {name!r}; expected one of {list(cls.__annotations__)}"
                )
            kw[name] = (
                tuple(float(v) for v in value.split(":"))
                if ":" in value
                else (int(value) if name == "corrupt_every" else float(value))
            )
        return cls(**kw)


def _within(window, t):
    return window is not None and window[0] <= t < window[1]


class LoopbackRobot:
    """The simulated robot's state, its socket and its fault injection."""

    def __init__(self, model_path, host="127.0.0.1", port=0, faults=Faults(), cmd_timeout=0.02):
        self.robot = load_robot(model_path)
        self.m = mujoco.MjModel.from_xml_path(str(model_path))
        self.d = mujoco.MjData(self.m)
        key = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_KEY, "home")
        if key >= 0:
            mujoco.mj_resetDataKeyframe(self.m, self.d, key)
        mujoco.mj_forward(self.m, self.d)
        jid = lambda n: mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, n)
        arm = [jid(n) for n in self.robot.joint_names]
        base = [jid(n) for n in self.robot.base_joint_names]
        self.arm_qpos, self.base_qpos = self.m.jnt_qposadr[arm], self.m.jnt_qposadr[base]
        act = {int(self.m.actuator_trnid[a, 0]): a for a in range(self.m.nu)}
        self.arm_act, self.base_act = [act[j] for j in arm], [act[j] for j in base]
        self.site = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_SITE, self.robot.tcp_site)
        self.body = int(self.m.site_bodyid[self.site])
        self.p0 = self.d.site_xpos[self.site].copy()
        self.R0 = self.d.site_xmat[self.site].reshape(3, 3).copy()
        self.nj, self.faults, self.cmd_timeout = self.robot.nj, faults, cmd_timeout
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)  # ride out stalls
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()
        self.receiver = protocol.Receiver(protocol.COMMAND, self.nj + 3)
        self.peer = None
        self.seq = self.sent_total = 0
        self.epoch = secrets.randbits(32)
        self.restarted = False
        self.sent = []  # the last two valid packets (for duplicates and late ones)
        extra = ("garbage", "nan_wrench", "stamp_lag", "restart")
        self.injected = {r: [] for r in protocol.REASONS} | {k: [] for k in extra}
        self.lost = 0  # gaps in the command sequence
        self.timeouts = 0  # ticks with no valid command for cmd_timeout
        self.cmd = np.zeros(self.nj + 3)
        self.cmd_time = -np.inf
        self.last_received = None  # the newest valid command's values

    def target(self, t):
        """The operator's target position in the world at operator time ``t``."""
        ts, dp = np.array([w[0] for w in OPERATOR]), np.array([w[1:] for w in OPERATOR])
        return self.p0 + np.array([np.interp(t, ts, dp[:, i]) for i in range(3)])

    def wrench_world(self, t):
        """The hand's [f, tau] on the TCP, world frame."""
        d, s = self.d, self.site
        p, R = d.site_xpos[s], d.site_xmat[s].reshape(3, 3)
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(self.m, d, mujoco.mjtObj.mjOBJ_SITE, s, vel, 0)
        w, v = vel[:3], vel[3:]
        quat, rotvec = np.zeros(4), np.zeros(3)
        mujoco.mju_mat2Quat(quat, (self.R0 @ R.T).ravel())
        mujoco.mju_quat2Vel(rotvec, quat, 1.0)
        f = HAND["stiffness"] * (self.target(t) - p) - HAND["damping"] * v
        tau = HAND["rot_stiffness"] * rotvec - HAND["rot_damping"] * w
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
            self.cmd, self.cmd_time, self.last_received = p.values, now, p.values

    def apply(self, t, now):
        """Commands and the operator's wrench into the model; one mj_step."""
        if now - self.cmd_time > self.cmd_timeout:
            self.timeouts += self.peer is not None
            self.cmd = np.zeros(self.nj + 3)
        d = self.d
        d.ctrl[self.arm_act] = self.cmd[: self.nj]
        vx, vy, wz = self.cmd[self.nj :]
        c, s = np.cos(d.qpos[self.base_qpos[2]]), np.sin(d.qpos[self.base_qpos[2]])
        d.ctrl[self.base_act] = (c * vx - s * vy, s * vx + c * vy, wz)  # body -> world rates
        f, tau = self.wrench_world(t) if self.peer is not None else (np.zeros(3), np.zeros(3))
        # xfrc_applied acts at the body's centre of mass: move the TCP wrench there.
        tau_com = tau + np.cross(d.site_xpos[self.site] - d.xipos[self.body], f)
        d.xfrc_applied[:] = 0
        d.xfrc_applied[self.body] = np.concatenate([f, tau_com])
        mujoco.mj_step(self.m, d)
        R = d.site_xmat[self.site].reshape(3, 3)
        return np.concatenate([R.T @ f, R.T @ tau])  # what a wrist F/T sensor measures

    def send(self, t, h_tool):
        """One state packet to the controller, spoiled as ``faults`` say."""
        fl = self.faults
        if self.peer is None or (fl.silent_after is not None and t >= fl.silent_after):
            return
        straggler = None
        if fl.restart_at is not None and t >= fl.restart_at and not self.restarted:
            self.restarted, straggler = True, self.sent[-1] if self.sent else None
            self.epoch, self.seq, self.sent = secrets.randbits(32), 0, []
        self.seq += 1
        self.sent_total += 1
        if self.restarted and not self.injected["restart"]:
            self.injected["restart"].append(self.seq)
        if _within(fl.nan_wrench, t):
            h_tool = np.full(6, np.nan)
            self.injected["nan_wrench"].append(self.seq)
        d = self.d
        values = np.concatenate([d.qpos[self.arm_qpos], d.qpos[self.base_qpos], h_tool])
        ack = self.receiver.last_seq or 0
        stamp = time.monotonic()
        if _within(fl.stamp_lag, t):
            stamp -= 0.1
            self.injected["stamp_lag"].append(self.seq)
        buf = protocol.encode(protocol.STATE, self.epoch, self.seq, ack, stamp, values)
        kind = None
        if _within(fl.garbage, t):
            kind = "garbage"
        elif fl.corrupt_every and self.seq % fl.corrupt_every == 0 and len(self.sent) == 2:
            kind = protocol.REASONS[(self.seq // fl.corrupt_every) % 4]  # not old_epoch
        if kind in ("garbage", "corrupt"):
            out = [_flip(buf, self.seq)]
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
        for b in out:
            self.sock.sendto(b, self.peer)

    def serve(self, duration, connect_timeout=60.0, period=1e-3):
        """Run until ``duration`` seconds after the first command (or a signal)."""
        start = time.monotonic()
        t_op, t_first = 0.0, None
        deadline, overruns = start, 0
        with SignalStop() as stop:
            while not stop.flag:
                deadline += period
                wait_until(deadline, 2e-4)
                now = time.monotonic()
                if now - deadline > period:
                    overruns += 1
                self.receive(now)
                if self.peer is None:
                    if now - start > connect_timeout:
                        raise TimeoutError(f"no controller in {connect_timeout} s")
                    mujoco.mj_step(self.m, self.d)  # standing still
                    continue
                t_first = t_first if t_first is not None else now
                t_op = now - t_first
                if t_op > duration:
                    break
                self.send(t_op, self.apply(t_op, now))
        return self.report(t_op, overruns)

    def report(self, t_op, overruns):
        """What happened, as a dict (JSON-serializable)."""
        p = self.d.site_xpos[self.site]
        goal = self.target(np.inf) - self.p0
        return {
            "operator_time_s": t_op,
            "operator_done": bool(t_op >= OPERATOR[-1][0]),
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


def _flip(buf: bytes, seed: int) -> bytes:
    """``buf`` with one bit of its values flipped (the CRC no longer matches)."""
    b = bytearray(buf)
    i = protocol.HEADER.size + seed % (len(b) - protocol.HEADER.size - protocol.CRC.size)
    b[i] ^= 1 << (seed % 8)
    return bytes(b)


def main(args):
    """``jaxcollab robot-sim``: serve, print the address first and a JSON summary last."""
    sim = LoopbackRobot(args.model, args.host, args.port, Faults.parse(args.faults))
    print(f"robot-sim listening on {sim.address[0]}:{sim.address[1]}", flush=True)
    report = sim.serve(args.duration)
    text = json.dumps(report)
    if args.summary:
        args.summary.write_text(text + "\n")
    print(text, flush=True)
    return 0
