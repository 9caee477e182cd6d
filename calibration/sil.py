"""Software in the loop: the ECU node and the simulator node in one process, in lockstep.

Every frame still goes through DBC encode -> bytes -> decode with E2E checks, as on
the bus; only the bus and the wall clock are gone. Per ECU tick: the simulator
integrates up to the tick time and hands over the frames it sent, the ECU ticks,
its frames reach the simulator for the next step. This is what calibration and
most tests use.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np

from acc_ecu.node import EcuNode
from acc_ecu.params import EcuParams
from dbc import Network
from vehicle_sim.node import SimNode
from vehicle_sim.scenario import Scenario
from vehicle_sim.vehicle import VehicleParams


@dataclass
class RunData:
    """What a run leaves behind, real-time or SIL: ground truth, the frames, the ECU timing."""

    truth: dict[str, np.ndarray]
    truth_meta: dict
    frames: list[can.Message]
    tick: dict
    wall_s: float


def lockstep(ecu: EcuNode, sim: SimNode, tick_s: float, epoch: float) -> tuple[list[can.Message], list[float]]:
    """Drive both nodes to the end of the scenario; return every frame and the CPU time of each ECU tick."""
    frames: list[can.Message] = []
    compute: list[float] = []
    clock = time.perf_counter
    k = 0
    while not sim.finished:
        t = k * tick_s
        sent = sim.advance(t, epoch)
        c0 = clock()
        for m in sent:
            ecu.receive(m, t)
        out = ecu.tick(t, epoch + t)
        compute.append(clock() - c0)
        for m in out:
            sim.receive(m)
        frames += sent
        frames += out
        k += 1
    return frames, compute


def run_sil(sc: Scenario, params: EcuParams, vehicle: VehicleParams, tick_s: float = 0.01,
            network: Network | None = None) -> RunData:
    """Run the scenario to its end as fast as the CPU allows."""
    network = network or Network.load()
    ecu = EcuNode(network, params, tick_s)
    sim = SimNode(network, sc, vehicle)
    epoch = time.time()
    sim.recorder.t0_epoch = epoch
    wall0 = time.perf_counter()
    frames, compute = lockstep(ecu, sim, tick_s, epoch)
    wall = time.perf_counter() - wall0
    comp = np.asarray(compute) * 1e3
    tick = {"ticks": len(compute), "period_nominal_ms": tick_s * 1e3, "period_mean_ms": tick_s * 1e3,
            "jitter_p50_ms": 0.0, "jitter_p99_ms": 0.0, "lateness_p99_ms": 0.0,
            "compute_p50_ms": float(np.percentile(comp, 50)), "compute_p99_ms": float(np.percentile(comp, 99)),
            "overruns": int((comp > tick_s * 1e3).sum()), "clock": "simulated"}
    return RunData(*sim.truth(), frames, tick, wall)


def write_trace(frames, path: str | Path) -> None:
    """Write frames with python-can's logger for the file's suffix (.blf, .asc, .log)."""
    logger = can.Logger(str(path))
    try:
        for m in frames:
            logger.on_message_received(m)
    finally:
        logger.stop()
