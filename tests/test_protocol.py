"""The UDP packet format round-trips; malformed, duplicated and late packets are refused."""

import numpy as np
import pytest

from jaxcollab.realtime import protocol

N = 16  # a state of the 7-joint robot: q (7), q_base (3), h_ext (6)


def packet(seq, values=None, magic=protocol.STATE):
    values = np.arange(N, dtype=float) if values is None else values
    return protocol.encode(magic, seq, 7, 12.5, values)


def test_round_trip():
    values = np.random.default_rng(0).normal(size=N)
    values[3] = np.nan  # a NaN is a float64 like any other; the loop's watchdog judges it
    buf = packet(2**32 + 5, values)
    assert len(buf) == protocol.size(N) == 24 + 8 * N + 4
    p = protocol.decode(buf, protocol.STATE, N)
    assert (p.seq, p.ack, p.stamp) == (5, 7, 12.5)  # seq wraps at 2**32
    np.testing.assert_array_equal(p.values, values)
    assert protocol.decode(packet(1, np.zeros(10), protocol.COMMAND), protocol.COMMAND, 10).seq == 1


def test_every_truncation_and_bit_flip_is_refused():
    buf = packet(9)
    rx = protocol.Receiver(protocol.STATE, N)
    for cut in range(len(buf)):
        assert rx.accept(buf[:cut]) is None
    for i in range(len(buf)):
        for bit in range(8):
            b = bytearray(buf)
            b[i] ^= 1 << bit
            assert rx.accept(bytes(b)) is None, f"flipped bit {bit} of byte {i} was accepted"
    assert rx.accept(buf + b"\0") is None  # too long
    assert rx.accepted == 0 and rx.last_seq is None
    assert rx.dropped["truncated"] == len(buf)
    assert rx.dropped["corrupt"] == 8 * len(buf) + 1


@pytest.mark.parametrize(
    "buf, reason",
    [
        (packet(1, magic=protocol.COMMAND), "corrupt"),  # a command where a state is due
        (protocol.encode(protocol.STATE, 1, 0, 0.0, np.zeros(N + 1)), "corrupt"),  # wrong size
        (b"", "truncated"),
        (bytes(range(200))[: protocol.size(N)], "corrupt"),  # junk of the right length
    ],
)
def test_malformed_reasons(buf, reason):
    rx = protocol.Receiver(protocol.STATE, N)
    assert rx.accept(buf) is None
    assert rx.dropped == {r: int(r == reason) for r in protocol.REASONS}


def test_duplicates_and_late_packets_are_dropped_across_the_wrap():
    rx = protocol.Receiver(protocol.STATE, N)
    seqs = [2**32 - 2, 2**32 - 1, 2**32 - 1, 0, 2**32 - 2, 1, 1, 0, 3]
    got = [rx.accept(packet(s)) for s in seqs]
    assert [p.seq for p in got if p is not None] == [2**32 - 2, 2**32 - 1, 0, 1, 3]
    assert rx.dropped == {"truncated": 0, "corrupt": 0, "duplicate": 2, "late": 2}
    assert protocol.newer(0, 2**32 - 1) and not protocol.newer(2**32 - 1, 0)
