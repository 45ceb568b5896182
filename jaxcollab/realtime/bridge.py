"""What the 1 kHz loop talks to: a robot that is read and commanded, here over UDP.

:class:`RobotInterface` is the whole contract; :class:`UdpBridge` implements it with
the packets of :mod:`jaxcollab.realtime.protocol` (the loopback robot of
:mod:`jaxcollab.realtime.loopback` is its peer; a real driver speaks the same protocol).
"""

import secrets
import socket
import time
from typing import NamedTuple, Protocol

import numpy as np

from jaxcollab.realtime import protocol


class Measurement(NamedTuple):
    """The robot's latest valid state packet."""

    epoch: int  # the robot's session id (a new one after each restart of the robot)
    seq: int  # the robot's sequence number
    stamp: float  # the robot's clock when it sent it [s]
    received: float  # our time.monotonic() when the loop read it [s]
    sent: float  # ``stamp`` on our clock (protocol.ClockMap): its age is now - sent [s]
    q: np.ndarray  # (nj,) arm joints [rad]
    q_base: np.ndarray  # (nb,) base pose (x, y, yaw) in the world [m, m, rad]
    h_ext: np.ndarray  # (6,) wrench at the TCP, tool frame [N, N m]
    clock: str = "ok"  # the clock map's verdict on its stamp: ok, future or resynced
    ack_age: float = float("inf")  # how long ago we sent the command it acknowledges [s]
    stopped: bool = False  # the robot says its command timeout holds it at rest


class RobotInterface(Protocol):
    """A robot the loop can read and command."""

    def read(self) -> Measurement | None:
        """The newest valid measurement so far (None before the first); never blocks."""

    def send(self, qdot: np.ndarray, xdot_base: np.ndarray) -> None:
        """Command arm joint velocities (nj,) and the base twist (vx, vy, wz) in B."""

    def take_resume(self) -> bool:
        """Whether a resume message arrived since the last call (optional)."""

    def close(self) -> None:
        """Release the connection."""


class UdpBridge:
    """The controller's end of the UDP protocol, talking to the robot at ``address``.

    The socket is connected, so datagrams from any other sender are discarded by the
    kernel. Invalid packets are counted in ``receiver.dropped`` and never returned. A
    new robot epoch (the robot restarted) resets the clock map; ``receiver.restarts``
    counts them. Commands carry this controller's own random ``epoch``. A state's
    ``ack`` tells how long ago we sent the command it acknowledges (``ack_age``: a bound
    on its age on our clock alone), which lets the clock map recover from a robot clock
    that jumped or drifts (:class:`jaxcollab.realtime.protocol.ClockMap`). Resume
    messages of the robot's current epoch are counted in ``resumes`` and handed out by
    :meth:`take_resume`.
    """

    ACKS = 4096  # send times remembered, by seq

    def __init__(
        self,
        address: tuple[str, int],
        nj: int,
        nb: int = 3,
        bind=("127.0.0.1", 0),
        stale_after=5e-3,
    ):
        self.nj, self.nb = nj, nb
        self.receiver = protocol.Receiver(protocol.STATE, nj + nb + 6)
        self.resume_receiver = protocol.Receiver(protocol.RESUME, 0)
        self.resumes = self._taken = 0
        self.sent_at = np.full(self.ACKS, -np.inf)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)  # ride out stalls
        self.sock.bind(bind)
        self.sock.connect(address)
        self.sock.setblocking(False)
        self.seq = 0
        self.epoch = secrets.randbits(32)
        self.clock = protocol.ClockMap(limit=stale_after)
        self.latest = None
        self.refused = 0  # ICMP "port unreachable": no robot listening yet

    def read(self) -> Measurement | None:
        while True:
            try:
                buf = self.sock.recv(4096)
            except BlockingIOError:
                return self.latest
            except ConnectionRefusedError:
                self.refused += 1
                continue
            if buf[:4] == protocol.RESUME:
                r = self.resume_receiver.accept(buf)
                if r is not None and r.epoch == self.receiver.epoch:
                    self.resumes += 1
                continue
            p = self.receiver.accept(buf)
            if p is not None:
                if self.latest is not None and p.epoch != self.latest.epoch:
                    self.clock.reset()
                v, nj, now = p.values, self.nj, time.monotonic()
                q_base, h_ext = v[nj : nj + self.nb], v[nj + self.nb :]
                acked = 0 <= (self.seq - p.ack) % 2**32 < self.ACKS and p.ack != 0
                ack_age = now - self.sent_at[p.ack % self.ACKS] if acked else np.inf
                sent, clock = self.clock.update(p.stamp, now, ack_age)
                stopped = bool(p.flags & protocol.STOPPED)
                self.latest = Measurement(
                    p.epoch,
                    p.seq,
                    p.stamp,
                    now,
                    sent,
                    v[:nj],
                    q_base,
                    h_ext,
                    clock,
                    ack_age,
                    stopped,
                )

    def send(self, qdot, xdot_base):
        self.seq += 1
        ack = self.receiver.last_seq or 0
        values = np.concatenate([qdot, xdot_base])
        now = time.monotonic()
        self.sent_at[self.seq % self.ACKS] = now
        try:
            self.sock.send(
                protocol.encode(protocol.COMMAND, self.epoch, self.seq, ack, now, values)
            )
        except ConnectionRefusedError:
            self.refused += 1

    def take_resume(self) -> bool:
        if self.resumes > self._taken:
            self._taken = self.resumes
            return True
        return False

    def close(self):
        self.sock.close()
