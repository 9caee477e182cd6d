"""A CAN bus as a resource: bit timing, arbitration by id, and per-node transmit queues.

Pure and clock-free: frames are offered with the time they reach their node's
transmit queue, :meth:`BusModel.advance` hands out the frames whose transmission
starts up to a given time, in the order a real bus would carry them. The embedded
server drives it with the wall clock, the SIL loop with simulated time, so the
two share one definition of what the bus can carry.

- **Throughput**: each frame holds the bus for its worst-case length in bits
  (stuff bits included, as in CAN schedulability analysis: 135 bits for 8 data
  bytes and an 11-bit id) at the bitrate. Worst case rather than the exact
  stuffing of each payload: it costs a formula instead of a CRC-15 per frame,
  and bus-load figures come out on the safe side.
- **Arbitration**: whenever the bus falls idle, the pending frame with the lowest
  id wins (the dominant-bit rule), whichever node it comes from.
- **Transmit queues**: a node holds at most ``queue_depth`` frames waiting for
  the bus, as a CAN controller and its driver do; a frame offered to a full
  queue is dropped and counted. So a babbling node starves lower-priority ids
  while it babbles, but cannot leave a backlog that outlives it.
- **Hand-over**: a frame reaches the receivers when it wins the bus. Its time on
  the wire (0.27 ms at 500 kbit/s) is accounted as occupancy of the bus, not
  added as latency, so an idle bus delivers at once and SIL's timing is that of
  an ideal bus whenever the bus is not oversubscribed.
"""

from __future__ import annotations

import heapq
from collections import deque
from dataclasses import dataclass, field
from typing import Generic, Hashable, TypeVar

F = TypeVar("F")
S = TypeVar("S", bound=Hashable)

DEFAULT_BITRATE = 500_000
DEFAULT_QUEUE_DEPTH = 64


def frame_bits(dlc: int, extended: bool = False) -> int:
    """Worst-case bits of a classic data frame with ``dlc`` bytes, stuffing and interframe space included.

    Davis, Burns, Bril, Lukkien, "Controller Area Network (CAN) schedulability
    analysis: refuted, revisited and revised" (2007), eq. 15.
    """
    n = 8 * min(max(dlc, 0), 8)
    if extended:
        return 67 + n + (54 + n - 1) // 4
    return 47 + n + (34 + n - 1) // 4


@dataclass
class BusLoad:
    """Busy time of the bus, in total and per window of ``window_s``."""

    window_s: float = 1.0
    busy_s: float = 0.0
    first_s: float | None = None
    last_s: float = 0.0
    windows: dict[int, float] = field(default_factory=dict)  # window index -> busy seconds

    def add(self, start_s: float, duration_s: float) -> None:
        if self.first_s is None:
            self.first_s = start_s
        self.busy_s += duration_s
        self.last_s = max(self.last_s, start_s + duration_s)
        k = int(start_s // self.window_s)
        self.windows[k] = self.windows.get(k, 0.0) + duration_s

    def summary(self) -> dict[str, float]:
        """Mean load over the span that carried frames, and the busiest window, as fractions."""
        if self.first_s is None:
            return {"load_mean": 0.0, "load_max_window": 0.0, "window_s": self.window_s}
        span = max(self.last_s - self.first_s, self.window_s)
        return {"load_mean": self.busy_s / span,
                "load_max_window": max(self.windows.values()) / self.window_s, "window_s": self.window_s}


@dataclass(frozen=True, slots=True)
class Delivery(Generic[F, S]):
    """A frame that won the bus: when its transmission started, who sent it, how long it waited."""

    frame: F
    source: S
    start_s: float
    queued_s: float  # from offer to start: queueing behind other frames and arbitration


class BusModel(Generic[F, S]):
    """The bus of one network; see the module docstring for what it models.

    ``offer`` must be called in non-decreasing order of time (an earlier time is
    taken as the latest one offered): the real-time server offers frames as they
    arrive, SIL offers each node's frames of a tick after the previous tick's.
    """

    def __init__(self, bitrate: int = DEFAULT_BITRATE, queue_depth: int = DEFAULT_QUEUE_DEPTH,
                 load_window_s: float = 1.0):
        if bitrate <= 0:
            raise ValueError(f"bitrate must be positive, got {bitrate}")
        if queue_depth < 1:
            raise ValueError(f"queue_depth must be at least 1, got {queue_depth}")
        self.bitrate, self.queue_depth = bitrate, queue_depth
        self._bit_s = 1.0 / bitrate
        self._arrivals: deque[tuple[float, int, int, F, S]] = deque()  # (t, seq, id, frame, source)
        self._contenders: list[tuple[int, int, float, F, S]] = []     # heap of (id, seq, t, frame, source)
        self._seq = 0
        self._last_offer_s = float("-inf")
        self.busy_until_s = float("-inf")
        self.queued: dict[S, int] = {}
        self.dropped: dict[S, int] = {}
        self.load = BusLoad(load_window_s)
        self.frames = 0
        self._started: list[Delivery[F, S]] = []

    def frame_time_s(self, dlc: int, extended: bool = False) -> float:
        return frame_bits(dlc, extended) * self._bit_s

    def offer(self, t_s: float, frame_id: int, dlc: int, frame: F, source: S, extended: bool = False) -> bool:
        """Put a frame in ``source``'s transmit queue at ``t_s``; False if that queue was full (dropped).

        Whatever would have started on the bus before ``t_s`` starts first, so a queue is judged as it
        stands at ``t_s`` however the caller batches its offers; frames offered at the same instant
        still contend by id.
        """
        t_s = max(t_s, self._last_offer_s)
        if self._contenders or self._arrivals:  # an empty bus has nothing to start first
            self._run(t_s, strict=True)
        if self.queued.get(source, 0) >= self.queue_depth:
            self.dropped[source] = self.dropped.get(source, 0) + 1
            return False
        self._last_offer_s = t_s
        # The 11-bit base id decides first; on equal bases a standard frame wins (SRR/IDE recessive).
        key = ((frame_id >> 18) << 19 | 1 << 18 | frame_id & 0x3FFFF) if extended else frame_id << 19
        self._arrivals.append((t_s, self._seq, key, (frame, dlc, extended), source))
        self._seq += 1
        self.queued[source] = self.queued.get(source, 0) + 1
        return True

    def next_start_s(self) -> float | None:
        """When the next pending frame will start, if nothing else arrives; ``None`` if none is pending."""
        if self._contenders:
            return max(self.busy_until_s, self._contenders[0][2])
        if self._arrivals:
            return max(self.busy_until_s, self._arrivals[0][0])
        return None

    def advance(self, until_s: float) -> list[Delivery[F, S]]:
        """Every frame whose transmission starts at or before ``until_s``, in bus order."""
        self._run(until_s)
        out, self._started = self._started, []
        return out

    def _run(self, until_s: float, strict: bool = False) -> None:
        """Start every frame due to start at ``until_s`` (``strict``: before it) on the bus."""
        out = self._started
        arrivals, contenders = self._arrivals, self._contenders
        while True:
            t_free = self.busy_until_s
            if not contenders:
                if not arrivals:
                    break
                t_free = max(t_free, arrivals[0][0])
            if t_free > until_s or (strict and t_free == until_s):
                break
            while arrivals and arrivals[0][0] <= t_free:
                t, seq, key, frame, source = arrivals.popleft()
                heapq.heappush(contenders, (key, seq, t, frame, source))
            _, _, t_offer, (frame, dlc, extended), source = heapq.heappop(contenders)
            duration = self.frame_time_s(dlc, extended)
            self.busy_until_s = t_free + duration
            self.queued[source] -= 1
            self.load.add(t_free, duration)
            self.frames += 1
            out.append(Delivery(frame, source, t_free, t_free - t_offer))

    def summary(self) -> dict:
        return {"bitrate": self.bitrate, "frames": self.frames, "queue_depth": self.queue_depth,
                "dropped": {str(k): v for k, v in self.dropped.items()}, **self.load.summary()}


def trace_load(frames, bitrate: int = DEFAULT_BITRATE, window_s: float = 1.0) -> dict:
    """Bus load of recorded frames (python-can messages, timestamps in seconds) at ``bitrate``: for a bus
    that reports none itself (SocketCAN, a trace from elsewhere)."""
    load = BusLoad(window_s)
    for m in frames:
        load.add(m.timestamp, frame_bits(m.dlc, m.is_extended_id) / bitrate)
    return {"bitrate": bitrate, "frames": len(frames), "dropped": {}, **load.summary()}
