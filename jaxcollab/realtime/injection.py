"""What ``jaxcollab robot-sim`` spoils on purpose (``--faults``): the state packets,
the sensor, the joints, the drives, the clock; and the operator's hand and reset button.
Times are the operator's, from the first command [s]."""

import dataclasses

from jaxcollab.errors import InvalidConfig
from jaxcollab.realtime import protocol


@dataclasses.dataclass(frozen=True)
class Faults:
    """Deliberate damage to the state packets and the robot; times from the first
    command [s]. Window kinds take ``T0:T1`` (some a value after), event kinds ``T``
    (some a value after); both may be given more than once."""

    corrupt_every: int = 0  # every Nth packet: in turn bit-flipped, truncated, dup., late
    silent_after: float | None = None  # stop sending state from then on
    nan_wrench: tuple = ()  # windows: a NaN wrench
    garbage: tuple = ()  # windows: every packet corrupt
    stamp_lag: tuple = ()  # windows: stamps 0.1 s old
    restart_at: tuple = ()  # events: restart (a new epoch, seq from 1; an old epoch's
    # packet is replayed right after, as a straggler)
    spike: tuple = ()  # windows T0:T1[:F]: the forces sent are F N (default 1e100)
    saturate: tuple = ()  # windows T0:T1[:F]: the sensor's x force stuck at F (250 N)
    q_jump: tuple = ()  # events T[:D]: one packet with q[0] off by D rad (default 1)
    q_frozen: tuple = ()  # windows: the joints sent stay as they were (a stuck encoder)
    wrench_frozen: tuple = ()  # windows: the wrench sent stays exactly as it was
    ignore_commands: tuple = ()  # windows: the drives apply zero whatever is commanded
    push: tuple = ()  # windows T0:T1:F: a hand pressing F N along world x as well
    release: tuple = ()  # windows: the operator's hand off the tool (then back gently)
    resume_at: tuple = ()  # events: send a resume message (the operator's reset button)
    stamp_future: tuple = ()  # events T[:S]: one packet stamped S s ahead (default 0.5)
    clock_step: tuple = ()  # events T:S: the robot's clock jumps by S s then
    clock_drift: float = 0.0  # the robot's clock runs this many ppm fast (< 0: slow)

    @classmethod
    def parse(cls, text: str) -> "Faults":
        """From ``"corrupt_every=40,nan_wrench=1.0:1.2,garbage=1.6:1.8,silent_after=2.4"``
        (every field's name; window and event kinds may repeat)."""
        scalar = {"corrupt_every": int, "silent_after": float, "clock_drift": float}
        names = [f.name for f in dataclasses.fields(cls)]
        kw = {}
        for item in filter(None, text.split(",")):
            name, _, value = item.partition("=")
            if name not in names:
                raise InvalidConfig(f"unknown fault {name!r}; expected one of {names}")
            if name in scalar:
                kw[name] = scalar[name](value)
            else:
                kw[name] = kw.get(name, ()) + (tuple(float(v) for v in value.split(":")),)
        return cls(**kw)


def within(windows, t):
    """The first window (t0, t1, ...) that holds ``t``, else None."""
    return next((w for w in windows if w[0] <= t < w[1]), None)


def due(events, t, done):
    """Events whose time has come and that were not yet counted in ``done``."""
    new = [e for i, e in enumerate(events) if e[0] <= t and i not in done]
    done.update(i for i, e in enumerate(events) if e[0] <= t)
    return new


def flip(buf: bytes, seed: int) -> bytes:
    """``buf`` with one bit of its values flipped (the CRC no longer matches)."""
    b = bytearray(buf)
    i = protocol.HEADER.size + seed % (len(b) - protocol.HEADER.size - protocol.CRC.size)
    b[i] ^= 1 << (seed % 8)
    return bytes(b)
