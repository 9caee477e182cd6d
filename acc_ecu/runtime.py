"""The real-time ECU: a fixed tick against absolute deadlines around :class:`EcuNode`.

Each tick drains every frame that arrived since the last one, runs the stack and
sends the frames that are due. The node's clock is the supervision clock (see
:mod:`acc_ecu.node`): ticks executed times the tick. It equals the tick's
deadline while the ECU keeps time; after a stall the slots the ECU missed are
not counted, so its inputs are not aged by time it could not look at them.
Input ages are whole ticks, exactly as in SIL. XCP commands are answered as they
are drained, calibration changes take effect before the stack runs, DAQ frames
follow the tick's outputs (:mod:`acc_ecu.xcp.port`).
"""

from __future__ import annotations

import time

import can

from acc_ecu.node import EcuNode
from acc_ecu.xcp.port import XcpPort
from hilbase.ticker import StopFlag, Ticker, TickStats


def run(bus: can.BusABC, node: EcuNode, duration_s: float | None = None,
        on_ready=None, xcp: XcpPort | None = None) -> TickStats:
    """Run until stopped (or for ``duration_s`` of wall time, or until the bus fails: then ``error`` is set);
    return the tick statistics. ``xcp``: the XCP slave, answered as its commands are drained."""
    flag = StopFlag()
    ticker = Ticker(node.tick_s)
    if on_ready is not None:
        on_ready()
    ticks = 0
    try:
        while not flag.stop:
            t = ticker.wait()
            if duration_s is not None and t >= duration_s:
                break
            now = ticks * node.tick_s
            ticks += 1
            while (msg := bus.recv(0.0)) is not None:
                if xcp is not None and xcp.accepts(msg):
                    xcp.send(bus, xcp.handle(msg, time.time()))
                else:
                    node.receive(msg, now)
            if xcp is not None:
                xcp.before_tick()
            stamp = time.time()
            for frame in node.tick(now, stamp):
                bus.send(frame)
            if xcp is not None:
                xcp.send(bus, xcp.after_tick(stamp))
    except can.CanError as e:  # the bus went away: stop, and still report
        ticker.stats.error = str(e)
    return ticker.stats
