"""What the 1 kHz loop records per tick and says in its log, and the timing summary and
plots made from the record."""

import dataclasses
import logging

import numpy as np

from jaxcollab.hardware import RESUME, WATCHDOG
from jaxcollab.sensing import CHECKS, TARE

log = logging.getLogger("jaxcollab.realtime.loop")

#: The watchdog's fault codes, as ``Record.fault`` holds them.
FAULTS = WATCHDOG


@dataclasses.dataclass
class Record:
    """Per-tick arrays (first ``n`` entries valid); times in seconds from the start."""

    start: np.ndarray  # when the tick began
    late: np.ndarray  # start - its deadline
    age: np.ndarray  # start - when the robot sent the measurement used, on our clock
    compute: np.ndarray  # time in the compiled step (0 where not called)
    busy: np.ndarray  # read + step + send
    fault: np.ndarray  # index into FAULTS
    seq: np.ndarray  # seq of the measurement used (-1: none)
    held: np.ndarray  # 1 where the safety layer held the commands toward zero
    checks: np.ndarray  # the step's plausibility checks that failed (bits of CHECKS)
    latched: np.ndarray  # 1 where a protective stop waited for its reset
    command: np.ndarray  # (n, nj + 3) qdot, xdot_base as sent
    n: int = 0
    skipped: int = 0  # deadlines passed without a tick (after an overrun)
    period: float = 1e-3

    @classmethod
    def empty(cls, n, n_cmd, period):
        z = lambda *s: np.zeros(s)
        i = lambda: np.full(n, -1, np.int64)
        return cls(
            z(n), z(n), z(n), z(n), z(n), i(), i(), z(n), i(), z(n), z(n, n_cmd), period=period
        )

    def trim(self):
        """The valid part, as a new record."""
        arrays = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        cut = {k: v[: self.n] for k, v in arrays.items() if isinstance(v, np.ndarray)}
        return Record(**(arrays | cut))


def summary(rec: Record) -> dict:
    """Timing and watchdog figures of a run [µs where named so]."""
    T = rec.period
    periods = np.diff(rec.start)
    jitter = np.abs(periods - T) if periods.size else np.zeros(1)
    stall = float((periods.max() - T) * 1e6) if periods.size else None
    computed = rec.compute[rec.compute > 0]
    pct = lambda x, p: float(np.percentile(x, p) * 1e6) if x.size else None
    # A missed deadline: a tick whose commands went out after the next tick was due.
    missed = int(np.sum(rec.late + rec.busy > T)) + rec.skipped
    return {
        "ticks": rec.n,
        "duration_s": float(rec.start[-1] + T) if rec.n else 0.0,
        "missed_deadlines": missed,
        "skipped_ticks": rec.skipped,
        "period_mean_us": float(periods.mean() * 1e6) if periods.size else None,
        "period_std_us": float(periods.std() * 1e6) if periods.size else None,
        "period_min_us": float(periods.min() * 1e6) if periods.size else None,
        "period_max_us": float(periods.max() * 1e6) if periods.size else None,
        "jitter_p99_us": pct(jitter, 99),
        "jitter_p999_us": pct(jitter, 99.9),
        "jitter_max_us": float(jitter.max() * 1e6),
        "longest_stall_us": stall,  # the longest gap between tick starts, less a period
        "late_max_us": float(rec.late.max() * 1e6) if rec.n else None,
        "compute_median_us": pct(computed, 50),
        "compute_p99_us": pct(computed, 99),
        "compute_p999_us": pct(computed, 99.9),
        "compute_max_us": float(computed.max() * 1e6) if computed.size else None,
        "busy_max_us": float(rec.busy.max() * 1e6) if rec.n else None,
        "faults": {name: int(np.sum(rec.fault == i)) for i, name in enumerate(FAULTS) if i},
        "held_ticks": int(np.sum(rec.held != 0)),
        "latched_ticks": int(np.sum(rec.latched != 0)),
        "checks": {
            n: int(np.sum((rec.checks.astype(np.int64) >> i) & 1)) for i, n in enumerate(CHECKS)
        },
    }


def plot(rec: Record, path):
    """Histograms of the periods and the step's computation times (PNG at ``path``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
    ax[0].hist(np.diff(rec.start) * 1e6, bins=200, log=True)
    ax[0].set_xlabel("period [µs]")
    ax[1].hist(rec.compute[rec.compute > 0] * 1e6, bins=200, log=True)
    ax[1].set_xlabel("compiled step [µs]")
    s = summary(rec)
    fig.suptitle(
        f"{s['ticks']} ticks, {s['missed_deadlines']} missed deadlines, "
        f"period std {s['period_std_us']:.1f} µs"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


_RESUME_TEXT = {
    "none": "none",
    "accepted": "accepted: commands ramp back",
    "refused_fault": "refused: a fault is present or cleared less than clear_time ago",
    "refused_hand": "refused: a hand is on the tool (release it, then resume)",
    "refused_tare": "refused: the tare is not done",
    "not_stopped": "ignored: no protective stop to reset",
}
_TARE_TEXT = {
    "refused_spread": "the wrench was not steady within the deadbands",
    "refused_bias": "the mean wrench is beyond tare_force_max / tare_torque_max "
    "(a hand on the tool?)",
    "refused_force": "a force is applied (the mean wrench differs from the last bias by "
    "more than the deadbands): no re-tare while a hand is on the tool",
}


class Events:
    """The loop's log: one line when a condition starts (at most one a second per kind,
    with a count of those left out) and when it ends; the tare's start and end, every
    refusal and its reason; a protective stop latched, a resume and its outcome."""

    def __init__(self, robot_io, step=None):
        self.robot_io, self.step = robot_io, step
        self.logged = {}  # kind -> [t, suppressed]
        self.fault, self.bits, self.tare, self.latched = 0, 0, TARE.index("done"), False
        self.window = []  # raw wrenches of the tare's current window (for its log lines)
        manual = step is not None and float(step.safety.manual_reset) > 0
        self.reset = (
            "release the tool, then send resume" if manual else "resumes once clear for clear_time"
        )

    def _once(self, kind, t, level, text, *args):
        last = self.logged.setdefault(kind, [-np.inf, 0])
        if t - last[0] < 1.0:
            last[1] += 1
            return
        more = f"; {last[1]} more in the last {t - last[0]:.1f} s" if last[1] else ""
        log.log(level, text + more, *args)
        self.logged[kind] = [t, 0]

    def tick(self, now, t, code, m, y, compute, resume):
        """One tick's events: ``now`` (monotonic) and ``t`` (from the start) [s]."""
        if code != self.fault:
            self._fault(code, self.fault, now, t, m, compute)
            self.fault = code
        if self.step is None:
            return
        nj = self.step.robot.nj
        bits, tare, latched, outcome = (int(v) for v in y[nj + 11 : nj + 15])
        new = bits & ~self.bits
        if new:
            names = [n for i, n in enumerate(CHECKS) if new >> i & 1]
            what = (
                ""
                if m is None
                else f"; q {np.round(m.q, 4).tolist()}, wrench {np.round(m.h_ext, 2).tolist()}"
            )
            self._once(
                "checks", t, logging.WARNING,
                "safety: implausible measurement at t=%.3f s: %s%s: commands to zero "
                "(category-2 stop)", t, ", ".join(names), what,
            )  # fmt: skip
        self.bits = bits
        self._tare(TARE[tare], t, m)
        if latched != self.latched:
            if latched:
                log.warning("safety: protective stop latched at t=%.3f s: %s", t, self.reset)
            else:
                log.info("safety: protective stop reset at t=%.3f s: commands ramp back", t)
            self.latched = latched
        if resume:
            level = logging.INFO if RESUME[outcome] == "accepted" else logging.WARNING
            log.log(level, "safety: resume at t=%.3f s: %s", t, _RESUME_TEXT[RESUME[outcome]])

    def _tare(self, tare, t, m):
        was = TARE[self.tare]
        if tare != "done" and was == "done":
            log.info("tare: started at t=%.3f s: hold still, nobody touching the tool", t)
        if tare in ("taring", "waiting") and m is not None and np.isfinite(m.h_ext).all():
            self.window.append(np.asarray(m.h_ext, float))
        if tare == "done" and was != "done":
            bias = np.asarray(self.step.safety_state.sensor.h_bias, float)
            log.info(
                "tare: done at t=%.3f s over %d samples: bias f %s N, tau %s N m",
                t, len(self.window), np.round(bias[:3], 3).tolist(), np.round(bias[3:], 4).tolist(),
            )  # fmt: skip
            self.window = []
        elif tare.startswith("refused"):
            w = np.array(self.window or [np.zeros(6)])
            self._once(
                tare, t, logging.WARNING,
                "tare: refused at t=%.3f s: %s (window: mean |f| %.2f N, |tau| %.3f N m, "
                "spread %.2f N, %.3f N m); holding, a new window starts",
                t, _TARE_TEXT[tare], np.linalg.norm(w.mean(0)[:3]), np.linalg.norm(w.mean(0)[3:]),
                np.ptp(w[:, :3], 0).max(), np.ptp(w[:, 3:], 0).max(),
            )  # fmt: skip
            self.window = []
        self.tare = TARE.index(tare)

    def _fault(self, new, old, now, t, m, compute):
        if new == 0:
            self._once(
                f"clear {old}", t, logging.INFO, "watchdog: %s cleared at t=%.3f s", FAULTS[old], t
            )
            return
        name = FAULTS[new]
        if name == "stale":
            why = (
                "no valid measurement yet"
                if m is None
                else f"last valid one sent {1e3 * (now - m.sent):.1f} ms ago"
            )
            dropped = getattr(getattr(self.robot_io, "receiver", None), "dropped", None)
            why += f"; packets dropped so far {dropped}" if dropped else ""
        else:
            why = {
                "nonfinite": lambda: f"non-finite measurement, seq {m.seq}",
                "overrun": lambda: f"the step took {1e3 * compute:.2f} ms",
                "not_ok": lambda: "the step refused its inputs, ok = 0",
                "restart": lambda: f"the robot restarted (epoch {m.epoch}): controller restarted",
                "stop": lambda: "stop requested",
                "stall": lambda: (
                    "nothing sent for longer than the robot's command timeout: "
                    "it has stopped by itself; commands restart from zero"
                ),
                "clock": lambda: (
                    f"the robot's stamp is {1e3 * (m.sent - now):.1f} ms in the "
                    "future of the clock map"
                ),
            }[name]()
        self._once(
            name, t, logging.WARNING,
            "watchdog: %s at t=%.3f s (%s): commands to zero (category-2 stop)", name, t, why,
        )  # fmt: skip
