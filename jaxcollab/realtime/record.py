"""What the 1 kHz loop records per tick, and the timing summary and plots made from it."""

import dataclasses

import numpy as np

#: The watchdog's fault codes, as ``Record.fault`` holds them.
FAULTS = ("none", "stale", "nonfinite", "overrun", "not_ok", "restart", "stop")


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
    command: np.ndarray  # (n, nj + 3) qdot, xdot_base as sent
    n: int = 0
    skipped: int = 0  # deadlines passed without a tick (after an overrun)
    period: float = 1e-3

    @classmethod
    def empty(cls, n, n_cmd, period):
        z = lambda *s: np.zeros(s)
        i = lambda: np.full(n, -1, np.int64)
        return cls(z(n), z(n), z(n), z(n), z(n), i(), i(), z(n), z(n, n_cmd), period=period)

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
