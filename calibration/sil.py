"""Software in the loop: the ECU node and the simulator node in one process, in lockstep, on a modelled bus.

Every frame still goes through DBC encode -> bytes -> decode with E2E checks, and
through the same bus model as the embedded bus (:class:`embedded_bus.model.BusModel`:
bitrate, arbitration by id, bounded transmit queues); only the wall clock and the
sockets are gone. Per ECU tick: the simulator integrates up to the tick time and
sends what fell due, the bus hands the ECU what won arbitration by then, the ECU
ticks, and its frames reach the simulator before its next step. An idle bus
delivers at once, so this is the ideal bus whenever the bus is not
oversubscribed; a babbling node starves lower ids here exactly as on the
embedded bus.

An optional *injector* (``calibration.inject``) sits between the nodes and the
bus: it may drop, delay, corrupt or add frames, deterministically.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import can
import numpy as np

from acc_ecu.node import EcuNode
from acc_ecu.params import EcuParams
from dbc import Network
from embedded_bus.model import DEFAULT_BITRATE, BusModel
from hilbase.ticker import TickStats
from vehicle_sim.node import SimNode
from vehicle_sim.scenario import Scenario
from vehicle_sim.vehicle import VehicleParams

SIM, ECU, OTHER = "sim", "ecu", "other"  # who sent a frame: the simulator, the ECU, any other node


class Injector(Protocol):
    def process(self, frames: list[can.Message], source: str, t_from_s: float,
                t_to_s: float) -> list[tuple[float, can.Message, str]]:
        """What reaches the bus from ``source`` for frames it sent in (t_from, t_to] (stamped with their simulated
        send time): (send time, frame, source),
        time-ordered; may drop, hold back, alter, and add frames from other senders (source ``other``)."""


@dataclass
class RunData:
    """What a run leaves behind, real-time or SIL: ground truth, the frames, the ECU timing, the bus."""

    truth: dict[str, np.ndarray]
    truth_meta: dict
    frames: list[can.Message]
    tick: dict
    wall_s: float
    bus: dict | None = None
    supervision: dict = field(default_factory=dict)  # what the ECU and the simulator saw of their inputs
    complete: bool = True
    incomplete_reason: str | None = None


def lockstep(ecu: EcuNode, sim: SimNode, tick_s: float, epoch: float, bus: BusModel | None = None,
             injector: Injector | None = None) -> tuple[list[can.Message], list[float]]:
    """Drive both nodes to the end of the scenario; return every frame as it went on the bus (timestamped
    when it won it) and the CPU time of each ECU tick.

    On Ctrl-C it stops at the tick it was in and returns what was done; the caller
    sees ``sim.finished`` false.
    """
    bus = bus or BusModel(DEFAULT_BITRATE)
    frames: list[can.Message] = []
    compute: list[float] = []
    to_ecu: list[can.Message] = []
    clock = time.perf_counter

    def offer(sent: list[can.Message], source: str, t_from: float, t_to: float) -> None:
        if injector is not None:
            items = injector.process(sent, source, t_from, t_to)
        else:
            items = [(m.timestamp, m, source) for m in sent]
        for t, m, src in items:
            bus.offer(t, m.arbitration_id, m.dlc, m, src, m.is_extended_id)

    def deliver(until_s: float, now_s: float) -> None:
        for d in bus.advance(until_s):
            m = d.frame
            m.timestamp = epoch + d.start_s
            frames.append(m)
            if d.source != SIM:
                sim.receive(m, now_s)
            if d.source != ECU:
                to_ecu.append(m)

    k, t_prev = 0, -tick_s
    try:
        while not sim.finished:
            t = k * tick_s
            offer(sim.advance(t, t), SIM, t_prev, t)  # stamped in simulated time until they win the bus
            deliver(t, t)
            c0 = clock()
            for m in to_ecu:
                ecu.receive(m, t)
            to_ecu.clear()
            out = ecu.tick(t, t)
            compute.append(clock() - c0)
            offer(out, ECU, t, t)
            deliver(t + sim.dt_s * 0.999, t)  # before the simulator's next step
            k, t_prev = k + 1, t
    except KeyboardInterrupt:
        pass
    return frames, compute


def run_sil(sc: Scenario, params: EcuParams, vehicle: VehicleParams, tick_s: float = 0.01,
            network: Network | None = None, bitrate: int = DEFAULT_BITRATE,
            injector: Injector | None = None, epoch: float | None = None) -> RunData:
    """Run the scenario to its end as fast as the CPU allows (or until Ctrl-C: then ``complete`` is False).

    Frames are stamped ``epoch`` (default: now) plus simulated time; a fixed epoch makes the KPIs
    independent of when the run happened, to the last bit (frame time minus epoch is then exact)."""
    network = network or Network.load()
    ecu = EcuNode(network, params, tick_s)
    sim = SimNode(network, sc, vehicle)
    bus: BusModel = BusModel(bitrate)
    epoch = time.time() if epoch is None else epoch
    sim.recorder.t0_epoch = epoch
    wall0 = time.perf_counter()
    frames, compute = lockstep(ecu, sim, tick_s, epoch, bus, injector)
    wall = time.perf_counter() - wall0
    done = sim.finished
    return RunData(*sim.truth(), frames, TickStats.simulated(tick_s, compute).summary(), wall, bus.summary(),
                   {"ecu": ecu.supervision_summary(), "sim": sim.supervision_summary()}, done,
                   None if done else f"interrupted (Ctrl-C) at t = {sim.t_s:.2f} s of {sc.duration_s:g} s")


def write_trace(frames, path: str | Path) -> None:
    """Write frames with python-can's logger for the file's suffix (.blf, .asc, .log)."""
    logger = can.Logger(str(path))
    try:
        for m in frames:
            logger.on_message_received(m)
    finally:
        logger.stop()
