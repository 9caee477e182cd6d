"""The real-time ECU: a fixed tick against absolute deadlines around :class:`EcuNode`.

Each tick drains every frame that arrived since the last one, runs the stack and
sends the frames that are due. The node sees the tick's deadline as "now", both
for the age of what it received (stamped at the drain) and for its send
schedule: input ages are then whole ticks, exactly as in SIL, and lateness of
the wake-up cannot make a due frame look early.
"""

from __future__ import annotations

import time

import can

from acc_ecu.node import EcuNode
from hilbase.ticker import StopFlag, Ticker, TickStats


def run(bus: can.BusABC, node: EcuNode, duration_s: float | None = None,
        on_ready=None) -> TickStats:
    """Run until stopped (or for ``duration_s``); return the tick statistics."""
    flag = StopFlag()
    ticker = Ticker(node.tick_s)
    if on_ready is not None:
        on_ready()
    while not flag.stop:
        t = ticker.wait()
        if duration_s is not None and t >= duration_s:
            break
        now = ticker.t0 + t
        while (msg := bus.recv(0.0)) is not None:
            node.receive(msg, now)
        for frame in node.tick(now, time.time()):
            bus.send(frame)
    return ticker.stats
