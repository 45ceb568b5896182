"""The UDP wire format between the controller and a robot (``docs/protocol.md``).

One datagram is one packet, little-endian::

    magic   4s   b"JCS2" (state, robot -> controller) or b"JCC2" (command, controller -> robot)
    n       u16  number of float64 values that follow the header
    flags   u16  state: bit 0 set while the robot's command timeout holds it stopped
    epoch   u32  the sender's session id, drawn at random when it starts
    seq     u32  sender's sequence number in this epoch, +1 per packet (wraps at 2**32)
    ack     u32  seq of the last packet the sender accepted from its peer
    stamp   f64  sender's CLOCK_MONOTONIC when the packet was made [s]
    values  n f64
    crc     u32  CRC-32 (zlib) of every byte before it

A state carries ``q (nj), q_base (3), h_ext (6, tool frame)``; a command carries
``qdot (nj), xdot_base (3: vx, vy, wz in B)``; a resume (``b"JCR2"``, robot ->
controller, no values) asks to reset a protective stop (docs/safety.md). A :class:`Receiver` drops, and counts
by reason, every packet that is truncated, corrupt (magic, size, CRC or a non-finite
stamp), duplicated (seq already accepted), late (older than one already accepted in
its epoch) or from an old epoch (a session the peer has since restarted from): those
are never returned, so never applied. A packet of a new epoch starts a new session
(the peer restarted: its sequence numbers start again). Values are not judged here: a
NaN is a valid float64 (the loop's watchdog refuses it).
"""

import math
import struct
import zlib
from typing import NamedTuple

import numpy as np

STATE, COMMAND, RESUME = b"JCS2", b"JCC2", b"JCR2"
HEADER = struct.Struct("<4sHHIIId")
CRC = struct.Struct("<I")
REASONS = ("truncated", "corrupt", "duplicate", "late", "old_epoch")
MAX_RETIRED = 64  # old epochs remembered (a restart a second for a minute)
MAX_RATE = 1e-3  # the largest clock-rate difference a resynchronisation learns [s/s]
STOPPED = 1  # state flag: the robot's command timeout holds it at rest


class Packet(NamedTuple):
    """A decoded, valid packet."""

    epoch: int
    seq: int
    ack: int
    stamp: float  # sender's monotonic clock [s]
    values: np.ndarray  # (n,) float64
    flags: int = 0  # STOPPED in a state: the robot's command timeout holds it at rest


def size(n: int) -> int:
    """Bytes of a packet with ``n`` values."""
    return HEADER.size + 8 * n + CRC.size


def encode(magic: bytes, epoch: int, seq: int, ack: int, stamp: float, values, flags=0) -> bytes:
    """One packet; ``values`` is anything float64-convertible, flat."""
    values = np.ascontiguousarray(values, dtype="<f8").ravel()
    body = (
        HEADER.pack(magic, values.size, flags, epoch % 2**32, seq % 2**32, ack % 2**32, stamp)
        + values.tobytes()
    )
    return body + CRC.pack(zlib.crc32(body))


def decode(buf: bytes, magic: bytes, n: int) -> Packet | str:
    """The packet in ``buf`` if well formed with ``n`` values, else the reason it is not:
    ``"truncated"`` (shorter than announced or than a header) or ``"corrupt"``."""
    if len(buf) < HEADER.size + CRC.size:
        return "truncated"
    got_magic, got_n, flags, epoch, seq, ack, stamp = HEADER.unpack_from(buf)
    if got_magic != magic or got_n != n:
        return "corrupt"
    if len(buf) != size(n):
        return "truncated" if len(buf) < size(n) else "corrupt"
    if CRC.unpack_from(buf, len(buf) - CRC.size)[0] != zlib.crc32(memoryview(buf)[: -CRC.size]):
        return "corrupt"
    if not math.isfinite(stamp):
        return "corrupt"
    values = np.frombuffer(buf, "<f8", n, HEADER.size).astype(float)
    return Packet(epoch, seq, ack, stamp, values, flags)


def newer(seq: int, last: int) -> bool:
    """Serial-number order (RFC 1982): ``seq`` after ``last`` modulo 2**32."""
    return 0 < (seq - last) % 2**32 < 2**31


class Receiver:
    """Validates incoming packets of one kind and size; counts what it drops.

    ``epoch`` is the peer's current session (None before the first packet);
    ``restarts`` counts the new sessions seen after the first.
    """

    def __init__(self, magic: bytes, n: int):
        self.magic, self.n = magic, n
        self.epoch = None
        self.retired = []  # epochs the peer has left, oldest first
        self.last_seq = None  # seq of the last accepted packet in this epoch
        self.accepted = 0
        self.restarts = 0
        self.dropped = dict.fromkeys(REASONS, 0)

    def accept(self, buf: bytes) -> Packet | None:
        """The packet if valid and newer than every accepted one of its epoch, else None."""
        p = decode(buf, self.magic, self.n)
        if isinstance(p, Packet):
            if p.epoch in self.retired:
                p = "old_epoch"
            elif p.epoch != self.epoch:
                if self.epoch is not None:
                    self.retired = [*self.retired[-MAX_RETIRED + 1 :], self.epoch]
                    self.restarts += 1
                self.epoch, self.last_seq = p.epoch, None
            elif not newer(p.seq, self.last_seq):
                p = "duplicate" if p.seq == self.last_seq else "late"
        if isinstance(p, str):
            self.dropped[p] += 1
            return None
        self.last_seq = p.seq
        self.accepted += 1
        return p


class ClockMap:
    """The peer's stamps on our clock: ``ours = stamp + offset``.

    ``offset`` is the smallest ``received - stamp`` seen (transit time plus the clocks'
    difference), allowed to grow by ``drift`` seconds a second plus the rate learnt at
    the last resynchronisation (the clocks' rates may differ), so a packet that waited
    in a queue, or one whose stamp is old, is seen as old.

    A stamp more than ``future`` (the staleness bound, by default) ahead of the map,
    once the map has settled (``settle``
    seconds after its first packet: until then transit times still fall as the
    first, slow packets are followed by faster ones), is not believed: it leaves the
    offset as it was and is reported as ``"future"`` (the loop stops on it). When the stamps
    disagree with the acknowledgements for ``resync`` seconds on end (every packet ahead
    of the map, or older than ``limit``, while each acknowledges a command we sent less
    than ``limit`` ago, so it is fresh), the map starts again from the current packet
    and, if the stamps had drifted away gradually (not jumped), learns the clocks' rate
    difference since the last start (at most :data:`MAX_RATE`): a clock that jumped or
    drifts recovers in bounded time.
    :meth:`reset` on a new epoch.
    """

    def __init__(self, drift=1e-4, future=5e-3, resync=1.0, limit=5e-3, settle=0.5):
        self.drift, self.future, self.resync, self.limit = drift, future, resync, limit
        self.settle = settle
        self.rate = 0.0
        self.reset()

    def reset(self):
        self.offset = self.last = self.bad_since = self.base = self.first = None
        self.rate = 0.0

    def update(self, stamp: float, received: float, ack_age: float = math.inf):
        """Take one packet's stamp, our time of receipt and how long ago we sent the
        command it acknowledges; ``(its send time on our clock, status)``, status one of
        ``"ok"``, ``"future"``, ``"resynced"``."""
        gap = received - stamp
        if self.offset is None:
            self.offset, self.last, self.base, self.first = gap, received, (received, gap), received
            return stamp + gap, "ok"
        grown = self.offset + (self.drift + self.rate) * max(received - self.last, 0)
        self.last = received
        ahead = gap < self.offset - self.future and received - self.first >= self.settle
        if (ahead or gap > grown + self.limit) and ack_age <= self.limit:
            if self.bad_since is None:  # a gradual drift crosses the limit by a little
                self.bad_since, self.gradual = received, 0 < gap - grown < 2 * self.limit
            if received - self.bad_since >= self.resync:
                t0, g0 = self.base
                if self.gradual:
                    rate = (gap - g0) / max(received - t0, 1e-9)
                    self.rate = min(max(rate, 0.0), MAX_RATE)
                self.offset, self.base, self.bad_since = gap, (received, gap), None
                return stamp + gap, "resynced"
        else:
            self.bad_since = None
        if ahead:
            return stamp + self.offset, "future"
        self.offset = min(grown, gap)
        return stamp + self.offset, "ok"
