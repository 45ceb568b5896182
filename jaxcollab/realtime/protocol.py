"""The UDP wire format between the controller and a robot (``hardware/PROTOCOL.md``).

One datagram is one packet, little-endian::

    magic   4s   b"JCS1" (state, robot -> controller) or b"JCC1" (command, controller -> robot)
    n       u16  number of float64 values that follow the header
    flags   u16  0 (reserved)
    seq     u32  sender's sequence number, +1 per packet (wraps at 2**32)
    ack     u32  seq of the last packet the sender accepted from its peer
    stamp   f64  sender's CLOCK_MONOTONIC when the packet was made [s]
    values  n f64
    crc     u32  CRC-32 (zlib) of every byte before it

A state carries ``q (nj), q_base (3), h_ext (6, tool frame)``; a command carries
``qdot (nj), xdot_base (3: vx, vy, wz in B)``. A :class:`Receiver` drops, and counts
by reason, every packet that is truncated, corrupt (magic, size or CRC), duplicated
(seq already accepted) or late (older than one already accepted): those are never
returned, so never applied. Values are not judged here: a NaN is a valid float64
(the loop's watchdog refuses it).
"""

import struct
import zlib
from typing import NamedTuple

import numpy as np

STATE, COMMAND = b"JCS1", b"JCC1"
HEADER = struct.Struct("<4sHHIId")
CRC = struct.Struct("<I")
REASONS = ("truncated", "corrupt", "duplicate", "late")


class Packet(NamedTuple):
    """A decoded, valid packet."""

    seq: int
    ack: int
    stamp: float  # sender's monotonic clock [s]
    values: np.ndarray  # (n,) float64


def size(n: int) -> int:
    """Bytes of a packet with ``n`` values."""
    return HEADER.size + 8 * n + CRC.size


def encode(magic: bytes, seq: int, ack: int, stamp: float, values) -> bytes:
    """One packet; ``values`` is anything float64-convertible, flat."""
    values = np.ascontiguousarray(values, dtype="<f8").ravel()
    body = HEADER.pack(magic, values.size, 0, seq % 2**32, ack % 2**32, stamp) + values.tobytes()
    return body + CRC.pack(zlib.crc32(body))


def decode(buf: bytes, magic: bytes, n: int) -> Packet | str:
    """The packet in ``buf`` if well formed with ``n`` values, else the reason it is not:
    ``"truncated"`` (shorter than announced or than a header) or ``"corrupt"``."""
    if len(buf) < HEADER.size + CRC.size:
        return "truncated"
    got_magic, got_n, _, seq, ack, stamp = HEADER.unpack_from(buf)
    if got_magic != magic or got_n != n:
        return "corrupt"
    if len(buf) != size(n):
        return "truncated" if len(buf) < size(n) else "corrupt"
    if CRC.unpack_from(buf, len(buf) - CRC.size)[0] != zlib.crc32(memoryview(buf)[: -CRC.size]):
        return "corrupt"
    values = np.frombuffer(buf, "<f8", n, HEADER.size).astype(float)
    return Packet(seq, ack, stamp, values)


def newer(seq: int, last: int) -> bool:
    """Serial-number order (RFC 1982): ``seq`` after ``last`` modulo 2**32."""
    return 0 < (seq - last) % 2**32 < 2**31


class Receiver:
    """Validates incoming packets of one kind and size; counts what it drops."""

    def __init__(self, magic: bytes, n: int):
        self.magic, self.n = magic, n
        self.last_seq = None  # seq of the last accepted packet
        self.accepted = 0
        self.dropped = dict.fromkeys(REASONS, 0)

    def accept(self, buf: bytes) -> Packet | None:
        """The packet if it is valid and newer than every accepted one, else None."""
        p = decode(buf, self.magic, self.n)
        if isinstance(p, Packet) and self.last_seq is not None and not newer(p.seq, self.last_seq):
            p = "duplicate" if p.seq == self.last_seq else "late"
        if isinstance(p, str):
            self.dropped[p] += 1
            return None
        self.last_seq = p.seq
        self.accepted += 1
        return p
