"""The UDP packet format round-trips; malformed, duplicated, late and old-epoch packets
are refused; a restarted peer is resynchronised; 100,000 random packets break nothing."""

import numpy as np
import pytest

from jaxcollab.realtime import protocol

pytestmark = pytest.mark.once  # NumPy bytes and float64 fields: no JAX dtype in it

N = 16  # a state of the 7-joint robot: q (7), q_base (3), h_ext (6)
EPOCH = 0xABCD1234


def packet(seq, values=None, magic=protocol.STATE, epoch=EPOCH, stamp=12.5):
    values = np.arange(N, dtype=float) if values is None else values
    return protocol.encode(magic, epoch, seq, 7, stamp, values)


def test_round_trip():
    values = np.random.default_rng(0).normal(size=N)
    values[3] = np.nan  # a NaN is a float64 like any other; the loop's watchdog judges it
    buf = packet(2**32 + 5, values)
    assert len(buf) == protocol.size(N) == 28 + 8 * N + 4
    p = protocol.decode(buf, protocol.STATE, N)
    assert (p.epoch, p.seq, p.ack, p.stamp) == (EPOCH, 5, 7, 12.5)  # seq wraps at 2**32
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
    assert rx.accepted == 0 and rx.last_seq is None and rx.epoch is None
    assert rx.dropped["truncated"] == len(buf)
    assert rx.dropped["corrupt"] == 8 * len(buf) + 1


@pytest.mark.parametrize(
    "buf, reason",
    [
        (packet(1, magic=protocol.COMMAND), "corrupt"),  # a command where a state is due
        (protocol.encode(protocol.STATE, 1, 1, 0, 0.0, np.zeros(N + 1)), "corrupt"),  # size
        (packet(1, stamp=np.nan), "corrupt"),  # a stamp that cannot be judged
        (packet(1, stamp=np.inf), "corrupt"),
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
    assert rx.dropped == {"truncated": 0, "corrupt": 0, "duplicate": 2, "late": 2, "old_epoch": 0}
    assert protocol.newer(0, 2**32 - 1) and not protocol.newer(2**32 - 1, 0)


def test_a_restarted_peer_is_resynchronised():
    """The robot restarts (new epoch, seq from 1): its packets are accepted at once (they
    were all dropped as late before epochs), and its old session's stragglers never."""
    rx = protocol.Receiver(protocol.STATE, N)
    assert [rx.accept(packet(s)) is not None for s in (1000, 1001, 1002)] == [True] * 3
    assert rx.accept(packet(1, epoch=7)) is not None  # restarted
    assert rx.accept(packet(1003)) is None  # a straggler of the old session
    assert rx.accept(packet(2, epoch=7)).seq == 2 and rx.accept(packet(2, epoch=7)) is None
    assert rx.restarts == 1 and rx.epoch == 7
    assert rx.dropped["old_epoch"] == 1 and rx.dropped["duplicate"] == 1


def test_clock_map_sees_queued_and_old_packets_as_old():
    """Staleness on the robot's stamps: a packet that waited, or carries an old stamp,
    maps to its send time on our clock, not to when we read it."""
    c = protocol.ClockMap(drift=1e-4)
    offset = 100.0  # our clock minus the robot's
    for k in range(1000):  # 1 ms apart, 50-150 us transit
        t = k * 1e-3
        sent, status = c.update(t, t + offset + 50e-6 + 100e-6 * (k % 3 == 0), ack_age=2e-3)
        assert abs(sent - (t + offset)) < 200e-6 and status == "ok"
    t = 1.0
    sent, status = c.update(t - 0.1, t + offset + 60e-6, ack_age=2e-3)
    assert sent == pytest.approx(t - 0.1 + offset, abs=2e-4) and status == "ok"
    # A robot clock 50 ppm slower than ours is followed (drift allowance 100 ppm).
    c = protocol.ClockMap(drift=1e-4)
    for k in range(60_000):
        t = k * 1e-3
        sent, _ = c.update(t * (1 - 5e-5), t + 50e-6)
    assert abs(sent - t) < 1e-3


def _ages(c, stamps, now, ack_age=2e-3):
    """Each packet's age on our clock by the map, and its status."""
    out = [c.update(s, t, ack_age) for s, t in zip(stamps, now)]
    return np.array([t - o[0] for t, o in zip(now, out)]), [o[1] for o in out]


def test_one_future_stamp_is_refused_and_does_not_lock_the_session():
    """The issue's case: one stamp 0.5 s in the future made every later packet look
    0.5 s old (\"sent 498.7 ms ago\"), for good. Now that packet alone is refused as
    "future" and the ones after it are fresh."""
    c = protocol.ClockMap()
    t = np.arange(3000) * 1e-3
    stamps = t - 7.0 + 1e-4  # another clock; 0.1 ms transit
    stamps[1500] += 0.5
    age, status = _ages(c, stamps, t)
    assert status[1500] == "future" and status.count("future") == 1
    assert np.all(np.abs(age[1501:]) < 1e-3), age[1501:].max()


@pytest.mark.parametrize("jump", [0.5, -0.5])
def test_a_robot_clock_that_jumps_recovers_within_the_resync_time(jump):
    """The robot's clock jumps (forward: every stamp ahead; back: every packet looks
    old) while the acknowledgements show the packets are fresh: after ``resync`` (1 s)
    the map starts again and the ages are right."""
    c = protocol.ClockMap(resync=1.0)
    t = np.arange(5000) * 1e-3
    stamps = t + 3.0 + (t >= 1.0) * jump
    age, status = _ages(c, stamps, t)
    bad = np.flatnonzero((np.abs(age) > 5e-3) | (np.array(status) == "future"))
    assert bad.min() >= 1000 and bad.max() < 2000 + 2, (bad.min(), bad.max())
    assert status.count("resynced") == 1 and c.rate == 0  # a jump teaches no rate
    # Without fresh acknowledgements (the packets might have queued), it never resyncs.
    c = protocol.ClockMap(resync=1.0)
    _, status = _ages(c, stamps, t, ack_age=np.inf)
    assert "resynced" not in status


def test_a_drifting_robot_clock_recovers_and_is_then_followed():
    """A robot clock 500 ppm slow (beyond the 100 ppm allowance): the packets look
    older and older, one stale spell, then the map learns the rate and follows it."""
    c = protocol.ClockMap(resync=1.0)
    t = np.arange(60_000) * 1e-3
    age, status = _ages(c, t * (1 - 5e-4), t)
    stale = age > 5e-3
    assert stale.any() and status.count("resynced") == 1
    assert c.rate == pytest.approx(5e-4, rel=0.05)
    assert not stale[np.flatnonzero(np.array(status) == "resynced")[0] :].any()


def test_resume_packets():
    """A resume message: its own magic, no values; refused like any packet if damaged."""
    buf = protocol.encode(protocol.RESUME, EPOCH, 1, 0, 1.0, ())
    rx = protocol.Receiver(protocol.RESUME, 0)
    assert rx.accept(buf).seq == 1 and rx.accept(buf) is None  # a duplicate
    assert protocol.Receiver(protocol.STATE, N).accept(buf) is None  # not a state
    b = bytearray(buf)
    b[10] ^= 4
    assert protocol.Receiver(protocol.RESUME, 0).accept(bytes(b)) is None


def test_fuzz_100k_random_packets():
    """100,000 packets: random bytes of random lengths, valid packets of random epochs,
    seqs and stamps (replayed, reordered), and valid packets with random damage.
    Nothing raises; every accepted packet is one that was made valid, of the current
    epoch, newer than the last accepted in it, and never of a retired epoch."""
    rng = np.random.default_rng(0)
    rx = protocol.Receiver(protocol.STATE, N)
    valid, sent, epochs = set(), [], [int(e) for e in rng.integers(0, 2**32, 12)]
    seq = dict.fromkeys(epochs, int(rng.integers(0, 2**32)))
    last_by_epoch, retired, current = {}, set(), None
    accepted = session = 0
    for i in range(100_000):
        kind = rng.integers(0, 6)
        if kind == 0:  # random bytes, random length
            buf = rng.bytes(int(rng.integers(0, 2 * protocol.size(N))))
        elif kind == 1:  # random bytes behind a right header prefix
            buf = packet(int(rng.integers(0, 2**32)))[:8] + rng.bytes(protocol.size(N) - 8)
        elif kind in (2, 3) or not sent:  # a fresh valid packet
            session = min(session + (rng.random() < 2e-4), len(epochs) - 1)  # restarts
            e = epochs[session if rng.random() < 0.9 else int(rng.integers(0, session + 1))]
            seq[e] = (seq[e] + int(rng.integers(-3, 5))) % 2**32
            vals = rng.normal(size=N) * 10.0 ** rng.integers(-300, 300, N)
            buf = packet(seq[e], vals, epoch=e, stamp=float(rng.normal() * 1e6))
            valid.add(buf)
            sent.append(buf)
        elif kind == 4:  # a replay, in random order
            buf = sent[int(rng.integers(max(0, len(sent) - 50), len(sent)))]
        else:  # a valid packet damaged: bits flipped, cut, or grown
            b = bytearray(sent[int(rng.integers(len(sent)))])
            for _ in range(int(rng.integers(1, 4))):
                b[int(rng.integers(len(b)))] ^= 1 << int(rng.integers(8))
            buf = bytes(b)[: int(rng.integers(len(b) - 1, len(b) + 1))] + rng.bytes(
                int(rng.integers(0, 2))
            )
        p = rx.accept(buf)
        if p is None:
            continue
        accepted += 1
        assert buf in valid, f"packet {i} accepted but never made valid"
        assert p.epoch not in retired, f"packet {i} of a retired epoch"
        if current is not None and p.epoch != current:
            retired.add(current)
        current = p.epoch
        last = last_by_epoch.get(p.epoch)
        assert last is None or protocol.newer(p.seq, last), f"packet {i} not newer"
        last_by_epoch[p.epoch] = p.seq
        np.testing.assert_array_equal(p.values, protocol.decode(buf, protocol.STATE, N).values)
    assert rx.accepted == accepted > 5000 and rx.restarts >= 2
    assert sum(rx.dropped.values()) + accepted == 100_000
    assert all(rx.dropped[r] > 0 for r in protocol.REASONS), rx.dropped
