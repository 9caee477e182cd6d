"""Fixed-period scheduling against absolute deadlines, with the timing statistics an ECU reports.

Deadlines are ``t0 + k * period`` so error never accumulates (no drift). An
overrun is a tick whose work is still running at the next deadline, or a wake-up
more than a whole period late; missed slots are skipped rather than run back to
back.
"""

from __future__ import annotations

import signal
import time
from dataclasses import dataclass, field

import numpy as np


@dataclass
class TickStats:
    """Per-tick start lateness and compute time, in seconds; ``clock`` says whose time the starts are in."""

    period_s: float
    starts_s: list[float] = field(default_factory=list)
    lateness_s: list[float] = field(default_factory=list)
    compute_s: list[float] = field(default_factory=list)
    overruns: int = 0
    clock: str = "wall"      # "wall": a real-time loop; "simulated": SIL, where only compute is real
    t0_epoch: float = 0.0    # wall-clock time of start 0 (real time)
    error: str | None = None  # why the loop stopped early (the bus went away), if it did

    @classmethod
    def simulated(cls, period_s: float, compute_s: list[float]) -> "TickStats":
        """A SIL run's ticks: on time by construction; a tick whose compute exceeds the period is an overrun."""
        return cls(period_s, [k * period_s for k in range(len(compute_s))], [0.0] * len(compute_s), compute_s,
                   sum(c > period_s for c in compute_s), "simulated")

    def late_episodes(self, threshold_s: float) -> list[tuple[float, float]]:
        """(epoch s when it began, duration s) of every start later than ``threshold_s``: when this loop
        was held up."""
        return [(self.t0_epoch + t - late, late) for t, late in zip(self.starts_s, self.lateness_s)
                if late > threshold_s]

    def summary(self) -> dict[str, float | int | str]:
        """Period mean, jitter (|period - nominal|) p50/p99, lateness and compute p50/p99, in ms."""
        ms = 1e3
        starts = np.asarray(self.starts_s)
        periods = np.diff(starts) if starts.size > 1 else np.array([self.period_s])
        jitter = np.abs(periods - self.period_s)
        comp = np.asarray(self.compute_s) if self.compute_s else np.zeros(1)
        late = np.asarray(self.lateness_s) if self.lateness_s else np.zeros(1)
        return {
            "ticks": len(self.starts_s),
            "period_nominal_ms": self.period_s * ms,
            "period_mean_ms": float(periods.mean() * ms),
            "jitter_p50_ms": float(np.percentile(jitter, 50) * ms),
            "jitter_p99_ms": float(np.percentile(jitter, 99) * ms),
            "lateness_p99_ms": float(np.percentile(late, 99) * ms),
            "lateness_max_ms": float(late.max() * ms),
            "compute_p50_ms": float(np.percentile(comp, 50) * ms),
            "compute_p99_ms": float(np.percentile(comp, 99) * ms),
            "overruns": self.overruns,
            "clock": self.clock,
        }


class Ticker:
    """Call :meth:`wait` at the top of each loop; it sleeps to the next absolute deadline."""

    def __init__(self, period_s: float, clock=time.monotonic, sleep=time.sleep):
        self.period_s = period_s
        self._clock, self._sleep = clock, sleep
        self.t0 = clock()
        self._k = 0
        self.stats = TickStats(period_s, t0_epoch=time.time())
        self._start = None

    def wait(self) -> float:
        """Sleep to the next deadline; return the tick's nominal time since t0 (seconds)."""
        if self._start is not None:
            self.stats.compute_s.append(self._clock() - self._start)
        deadline = self.t0 + self._k * self.period_s
        now = self._clock()
        overrun = now >= deadline and self._start is not None  # the last tick's work ran into this deadline
        if now < deadline:
            self._sleep(deadline - now)
            now = self._clock()
        late = now - deadline
        if late > self.period_s:  # whole slots missed (long work, or woken far too late)
            overrun = True
            skipped = int(late // self.period_s)
            self._k += skipped
            deadline += skipped * self.period_s
            late = now - deadline
        self.stats.overruns += overrun
        self.stats.starts_s.append(now - self.t0)
        self.stats.lateness_s.append(late)
        self._start = now
        nominal = self._k * self.period_s
        self._k += 1
        return nominal


class StopFlag:
    """Set by SIGINT/SIGTERM so a loop ends at a tick boundary and can still report."""

    def __init__(self):
        self.stop = False
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._set)

    def _set(self, *_):
        self.stop = True
