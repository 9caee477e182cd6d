"""SIL speed, ECU step time and real-time tick jitter, printed as a table and written as JSON.

- SIL speed: simulated seconds per wall second for a 60 s scenario (the report's
  sinusoidal lead, with noise), frames going through the full codec.
- ECU step: the stack's pure step, and the whole ECU tick (decode + supervise +
  step + encode), p50/p99 over that run's inputs.
- Real-time jitter: a real three-process run over the embedded bus; the ECU's
  tick period jitter and lateness p50/p99 as it reports them.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from acc_ecu.node import EcuNode
from acc_ecu.params import EcuParams
from calibration.run import RunRequest, execute
from calibration.sil import run_sil
from dbc import Network
from vehicle_sim import scenario as scenarios
from vehicle_sim.node import SimNode
from vehicle_sim.vehicle import VehicleParams

SCENARIO = "lead-sinusoidal-noisy"


def sil_speed(network: Network, duration_s: float, repeats: int) -> dict:
    sc = dataclasses.replace(scenarios.load(SCENARIO), duration_s=duration_s)
    walls = []
    for _ in range(repeats):
        data = run_sil(sc, EcuParams(), VehicleParams(), 0.01, network)
        walls.append(data.wall_s)
    best = min(walls)
    return {"scenario": f"{SCENARIO} ({duration_s:.0f} s)", "wall_s_best": best,
            "realtime_factor_best": duration_s / best, "realtime_factor_median": duration_s / float(np.median(walls)),
            "frames": len(data.frames)}


def ecu_step(network: Network, duration_s: float) -> dict:
    """Replay one SIL run tick by tick, timing the stack step and the whole node tick separately."""
    sc = dataclasses.replace(scenarios.load(SCENARIO), duration_s=duration_s)
    params = EcuParams()
    ecu = EcuNode(network, params, 0.01)
    sim = SimNode(network, sc, VehicleParams())
    step_s, tick_s = [], []
    clock = time.perf_counter
    k = 0
    while not sim.finished:
        t = k * 0.01
        sent = sim.advance(t)
        c0 = clock()
        for m in sent:
            ecu.receive(m, t)
        inputs = ecu.inputs(t)
        c1 = clock()
        ecu.stack.step(inputs, ecu.state)  # timed alone; the node's own tick below advances the state
        c2 = clock()
        out = ecu.tick(t)
        c3 = clock()
        step_s.append(c2 - c1)
        tick_s.append((c1 - c0) + (c3 - c2))
        for m in out:
            sim.receive(m)
        k += 1
    us = lambda xs, q: float(np.percentile(np.asarray(xs) * 1e6, q))
    return {"ticks": k, "stack_step_p50_us": us(step_s, 50), "stack_step_p99_us": us(step_s, 99),
            "node_tick_p50_us": us(tick_s, 50), "node_tick_p99_us": us(tick_s, 99)}


def realtime_jitter(duration_s: float) -> dict:
    sc = dataclasses.replace(scenarios.load(SCENARIO), duration_s=duration_s)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "bench.toml"
        path.write_text(_to_toml(sc))
        s = execute(RunRequest(str(path), out_dir=Path(d) / "out", plot=False))
    tk = s["tick"]
    return {"duration_s": duration_s, **{k: tk[k] for k in ("ticks", "period_mean_ms", "jitter_p50_ms",
                                                            "jitter_p99_ms", "lateness_p99_ms",
                                                            "compute_p50_ms", "compute_p99_ms", "overruns")}}


def _to_toml(sc) -> str:
    tg = sc.targets[0]
    return (f'name = "bench"\nduration_s = {sc.duration_s}\n[ego]\ninitial_speed_mps = {sc.ego.initial_speed_mps}\n'
            f'set_speed_mps = {sc.ego.set_speed_mps}\ntime_gap_s = {sc.ego.time_gap_s}\n[[targets]]\n'
            f'initial_gap_m = {tg.initial_gap_m}\nlane = 0\nspeed_t_s = {list(tg.speed_t_s)}\n'
            f'speed_mps = {list(tg.speed_mps)}\nspeed_sine_amplitude_mps = {tg.sine_amplitude_mps}\n'
            f'speed_sine_period_s = {tg.sine_period_s}\n[sensors]\nnoise = true\nseed = {sc.seed}\n')


def main(argv: list[str]) -> None:
    quick = "--quick" in argv
    network = Network.load()
    results = {
        "sil": sil_speed(network, 20.0 if quick else 60.0, 1 if quick else 3),
        "ecu_step": ecu_step(network, 20.0 if quick else 60.0),
        "realtime": realtime_jitter(10.0 if quick else 30.0),
    }
    for name, r in results.items():
        print(f"{name}:")
        for k, v in r.items():
            print(f"  {k:28s} {v:.4g}" if isinstance(v, float) else f"  {k:28s} {v}")
    out = Path("benchmarks") / "results.json"
    out.write_text(json.dumps(results, indent=2))
    print(f"written to {out}")


if __name__ == "__main__":
    main(sys.argv[1:])
