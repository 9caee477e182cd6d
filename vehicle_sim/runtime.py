"""The real-time simulator: it sleeps until a frame is due or one arrives, then integrates up to that moment.

The integration grid stays 1 ms and follows this process's monotonic clock: on
waking it integrates every step since the last wake at once (frames that fell
due meanwhile go out stamped at their own steps), so simulated time never drifts
from wall time, and the process does not wake every millisecond for nothing.
An arriving ECU frame wakes it too, so the steps before the frame use the old
command and the ones after it the new, as with a 1 ms loop.

Supervision clock: each wake credits the time since the last one, but at most
``MAX_CREDIT_S`` (the longest planned sleep, plus slack). A wake later than that
means this process or the machine was held up, and that time does not count
against the ECU's frames, which could not have arrived meanwhile either.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import can

from embedded_bus.stats import Histogram, episodes_json
from vehicle_sim.node import SimNode

MAX_SLEEP_S = 0.010           # wake at least this often (a frame is due every 10 ms anyway)
MAX_CREDIT_S = MAX_SLEEP_S + 0.002
LATE_WAKE_S = 0.005           # a wake for a due frame this late is logged with its time


@dataclass
class WakeStats:
    """How the event loop kept time: wakes, how late the wakes for due frames were, and the late ones."""

    t0_epoch: float = 0.0
    wakes: int = 0
    frames_in: int = 0
    lateness: Histogram = field(default_factory=Histogram)
    late: list[tuple[float, float]] = field(default_factory=list)  # (epoch s, lateness s)
    error: str | None = None  # why the loop stopped early (the bus went away), if it did

    def summary(self, wall_s: float) -> dict:
        return {"wakes": self.wakes, "wakes_per_s": self.wakes / wall_s if wall_s > 0 else 0.0,
                "frames_in": self.frames_in, "lateness": self.lateness.summary_ms(),
                "late_wakes": episodes_json(self.late), "error": self.error}


def run(bus: can.BusABC, node: SimNode, should_stop=lambda: False) -> WakeStats:
    """Run the scenario to its end in real time (or until ``should_stop``, or until the bus fails: then
    ``error`` is set); return the loop's timing."""
    epoch, t0 = time.time(), time.monotonic()
    node.recorder.t0_epoch = epoch
    stats = WakeStats(epoch)
    sup, last = 0.0, t0
    try:
        while not node.finished and not should_stop():
            due = node.next_due_s()
            wake_at = min(t0 + due, last + MAX_SLEEP_S)
            msg = bus.recv(max(0.0, wake_at - time.monotonic()))
            now = time.monotonic()
            sup += min(now - last, MAX_CREDIT_S)
            last = now
            t = now - t0
            stats.wakes += 1
            if msg is None and t >= due:
                stats.lateness.add(t - due)
                if t - due > LATE_WAKE_S:
                    stats.late.append((epoch + due, t - due))
            for frame in node.advance(t, sup, epoch):
                bus.send(frame)
            while msg is not None:
                stats.frames_in += 1
                node.receive(msg, sup)
                msg = bus.recv(0.0)
    except can.CanError as e:  # the bus went away: stop where we are, and still report
        stats.error = str(e)
    return stats
