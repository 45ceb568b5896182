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


class RobotInterface(Protocol):
    """A robot the loop can read and command."""

    def read(self) -> Measurement | None:
        """The newest valid measurement so far (None before the first); never blocks."""

    def send(self, qdot: np.ndarray, xdot_base: np.ndarray) -> None:
        """Command arm joint velocities (nj,) and the base twist (vx, vy, wz) in B."""

    def close(self) -> None:
        """Release the connection."""


class UdpBridge:
    """The controller's end of the UDP protocol, talking to the robot at ``address``.

    The socket is connected, so datagrams from any other sender are discarded by the
    kernel. Invalid packets are counted in ``receiver.dropped`` and never returned. A
    new robot epoch (the robot restarted) resets the clock map; ``receiver.restarts``
    counts them. Commands carry this controller's own random ``epoch``.
    """

    def __init__(self, address: tuple[str, int], nj: int, nb: int = 3, bind=("127.0.0.1", 0)):
        self.nj, self.nb = nj, nb
        self.receiver = protocol.Receiver(protocol.STATE, nj + nb + 6)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)  # ride out stalls
        self.sock.bind(bind)
        self.sock.connect(address)
        self.sock.setblocking(False)
        self.seq = 0
        self.epoch = secrets.randbits(32)
        self.clock = protocol.ClockMap()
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
            p = self.receiver.accept(buf)
            if p is not None:
                if self.latest is not None and p.epoch != self.latest.epoch:
                    self.clock.reset()
                v, nj, now = p.values, self.nj, time.monotonic()
                q_base, h_ext = v[nj : nj + self.nb], v[nj + self.nb :]
                sent = self.clock.update(p.stamp, now)
                self.latest = Measurement(p.epoch, p.seq, p.stamp, now, sent, v[:nj], q_base, h_ext)

    def send(self, qdot, xdot_base):
        self.seq += 1
        ack = self.receiver.last_seq or 0
        values = np.concatenate([qdot, xdot_base])
        try:
            self.sock.send(
                protocol.encode(
                    protocol.COMMAND, self.epoch, self.seq, ack, time.monotonic(), values
                )
            )
        except ConnectionRefusedError:
            self.refused += 1

    def close(self):
        self.sock.close()
