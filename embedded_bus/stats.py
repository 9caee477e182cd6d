"""Bounded timing statistics for long-running bus nodes: latency histograms and per-id gaps.

A node may run for hours, so nothing here grows with the number of frames: a
latency distribution is a histogram with log-spaced bins (about 2.3 % wide, so a
p99.99 is read to within that), and per-id gaps keep their maximum and the
largest few episodes with their times.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

_BINS_PER_DECADE = 100
_LO_S, _HI_S = 1e-6, 100.0  # 1 us .. 100 s


class Histogram:
    """Counts of durations in log-spaced bins between 1 us and 100 s, plus the exact min and max."""

    def __init__(self) -> None:
        n = int(round(math.log10(_HI_S / _LO_S) * _BINS_PER_DECADE))
        self._edges = [_LO_S * 10 ** (k / _BINS_PER_DECADE) for k in range(n + 1)]
        self._counts = [0] * (n + 2)  # below the first edge, the bins, above the last edge
        self.n = 0
        self.max_s = 0.0
        self.min_s = math.inf

    def add(self, x_s: float) -> None:
        self._counts[bisect.bisect_right(self._edges, x_s)] += 1
        self.n += 1
        if x_s > self.max_s:
            self.max_s = x_s
        if x_s < self.min_s:
            self.min_s = x_s

    def remove(self, x_s: float) -> None:
        """Take one sample of ``x_s`` out again (to look at a distribution without some known episodes);
        the maximum becomes the upper edge of the highest bin left."""
        k = bisect.bisect_right(self._edges, x_s)
        if self._counts[k]:
            self._counts[k] -= 1
            self.n -= 1
            top = max((j for j, c in enumerate(self._counts) if c), default=None)
            self.max_s = 0.0 if top is None else min(self.max_s, self._edges[min(top, len(self._edges) - 1)])

    def merge(self, other: "Histogram") -> None:
        for k, c in enumerate(other._counts):
            self._counts[k] += c
        self.n += other.n
        self.max_s = max(self.max_s, other.max_s)
        self.min_s = min(self.min_s, other.min_s)

    def quantile(self, q: float) -> float:
        """The upper edge of the bin holding the q-quantile (never below the true value), capped at max."""
        if self.n == 0:
            return math.nan
        rank = q * self.n
        seen = 0
        for k, c in enumerate(self._counts):
            seen += c
            if seen >= rank and c:
                edge = self._edges[min(k, len(self._edges) - 1)]
                return min(edge, self.max_s)
        return self.max_s

    def to_json(self) -> dict:
        """Sparse form (bin index -> count) that :meth:`from_json` reads back, for merging across runs."""
        return {"n": self.n, "min_s": None if self.n == 0 else self.min_s, "max_s": self.max_s,
                "bins": {str(k): c for k, c in enumerate(self._counts) if c}}

    @classmethod
    def from_json(cls, d: dict) -> "Histogram":
        h = cls()
        for k, c in d["bins"].items():
            h._counts[int(k)] = c
        h.n, h.max_s = d["n"], d["max_s"]
        h.min_s = math.inf if d["min_s"] is None else d["min_s"]
        return h

    def summary_ms(self) -> dict[str, float]:
        ms = 1e3
        return {"n": self.n, "p50_ms": self.quantile(0.5) * ms, "p99_ms": self.quantile(0.99) * ms,
                "p9999_ms": self.quantile(0.9999) * ms, "max_ms": self.max_s * ms}


def episodes_json(episodes: list[tuple[float, float]], keep: int = 1000) -> list[dict]:
    """(start epoch s, duration s) episodes of a loop being held up, as JSON, the last ``keep``."""
    return [{"epoch_s": t, "late_ms": d * 1e3} for t, d in episodes[-keep:]]


@dataclass
class Largest:
    """The ``keep`` largest samples with the time they were taken: to tell what caused a tail."""

    keep: int = 200
    items: list[tuple[float, float]] = field(default_factory=list)  # (value, epoch s), largest first

    def add(self, value: float, t_s: float) -> None:
        if len(self.items) < self.keep or value > self.items[-1][0]:
            bisect.insort(self.items, (value, t_s), key=lambda e: -e[0])
            del self.items[self.keep:]

    def to_json(self) -> list[dict]:
        return [{"ms": v * 1e3, "epoch_s": t} for v, t in self.items]


@dataclass
class Gaps:
    """Per id: the largest gap between consecutive frames, and the ``keep`` largest episodes (end time, gap)."""

    keep: int = 20
    last_s: dict[int, float] = field(default_factory=dict)
    max_gap_s: dict[int, float] = field(default_factory=dict)
    episodes: list[tuple[float, int, float]] = field(default_factory=list)  # (gap, id, end time), largest first

    def add(self, frame_id: int, t_s: float) -> None:
        last = self.last_s.get(frame_id)
        self.last_s[frame_id] = t_s
        if last is None:
            return
        gap = t_s - last
        if gap > self.max_gap_s.get(frame_id, 0.0):
            self.max_gap_s[frame_id] = gap
        if len(self.episodes) < self.keep or gap > self.episodes[-1][0]:
            bisect.insort(self.episodes, (gap, frame_id, t_s), key=lambda e: -e[0])
            del self.episodes[self.keep:]

    def to_json(self) -> dict:
        return {"max_gap_ms": {f"0x{k:03X}": v * 1e3 for k, v in sorted(self.max_gap_s.items())},
                "largest": [{"id": f"0x{i:03X}", "gap_ms": g * 1e3, "end_epoch_s": t} for g, i, t in self.episodes]}
