"""The real-time simulator: the integration grid follows this process's monotonic clock.

Every millisecond it takes the actuator frames that arrived, integrates up to
now and sends what fell due. If the process is late it integrates the missed
steps at once, so simulated time never drifts from wall time.
"""

from __future__ import annotations

import time

import can

from hilbase.ticker import Ticker, TickStats
from vehicle_sim.node import SimNode

LOOP_S = 0.001


def run(bus: can.BusABC, node: SimNode, should_stop=lambda: False) -> TickStats:
    """Run the scenario to its end in real time; return the loop's timing statistics."""
    ticker = Ticker(LOOP_S)
    epoch = time.time()
    node.recorder.t0_epoch = epoch
    while not node.finished and not should_stop():
        t = ticker.wait()
        while (msg := bus.recv(0.0)) is not None:
            node.receive(msg)
        for frame in node.advance(t, epoch):
            bus.send(frame)
    return ticker.stats
