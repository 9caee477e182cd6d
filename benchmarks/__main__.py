"""SIL speed, ECU step time and real-time tick jitter, printed and written to benchmarks/results.json.

- SIL speed: simulated seconds per wall second for a 60 s scenario (the report's
  sinusoidal lead, with noise), every frame through the full codec.
- ECU step, per upper controller: the controller's step, the stack's pure step,
  and the whole ECU tick (decode, supervise, step, encode), p50/p99 over a run.
- Calibration sessions (:mod:`benchmarks.calibrate`): one default session of each target,
  wall time and evaluations per second (``--quick``: skipped).
- Real time (:mod:`benchmarks.realtime`): 20 runs of the default scenario on an
  idle machine and 10 with a CPU-bound process on the other core (``--quick``:
  2 and 1), a stall detector beside them: faults per run with their causes,
  host stalls, worst gap per frame id, relay latency, CPU per process, tick
  jitter and overruns.
- XCP (:mod:`benchmarks.xcp`): the ECU's tick with no master, a polling master,
  DAQ of every measurement, and both (2 runs each; ``--quick``: 1).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import shutil
import time
from pathlib import Path

import numpy as np

from acc_ecu.node import EcuNode
from acc_ecu.params import EcuParams
from acc_ecu.upper import REGISTRY
from benchmarks import calibrate, xcp
from benchmarks.realtime import campaign
from calibration.sil import lockstep, run_sil
from dbc import Network
from vehicle_sim import scenario as scenarios
from vehicle_sim.node import SimNode
from vehicle_sim.vehicle import VehicleParams

SCENARIO = "lead-sinusoidal-noisy"


def _scenario(duration_s: float):
    return dataclasses.replace(scenarios.load(SCENARIO), duration_s=duration_s)


def sil_speed(network: Network, duration_s: float, repeats: int) -> dict:
    walls = [run_sil(_scenario(duration_s), EcuParams(), VehicleParams(), 0.01, network).wall_s
             for _ in range(repeats)]
    return {"scenario": f"{SCENARIO} ({duration_s:.0f} s)", "repeats": repeats, "wall_s_best": min(walls),
            "realtime_factor_best": duration_s / min(walls),
            "realtime_factor_median": duration_s / float(np.median(walls))}


def _timed(fn, sink: list[float]):
    """Benchmark instrumentation: ``fn`` that appends its own duration to ``sink``."""
    def timed(*args):
        c0 = time.perf_counter()
        result = fn(*args)
        sink.append(time.perf_counter() - c0)
        return result
    return timed


def ecu_step(network: Network, duration_s: float, controller: str) -> dict:
    """One SIL run with the upper controller's step and the stack's step timed on their own
    (the lockstep itself times the whole ECU tick: decode, supervise, step, encode)."""
    params = dataclasses.replace(EcuParams(), controller=controller)
    ecu = EcuNode(network, params, 0.01)
    sim = SimNode(network, _scenario(duration_s), VehicleParams())
    upper_s: list[float] = []
    stack_s: list[float] = []
    _, ctrl = ecu.stack.designs.get(params.spacing.default_time_gap_s)
    ctrl.step = _timed(ctrl.step, upper_s)
    ecu.stack.step = _timed(ecu.stack.step, stack_s)
    _, tick_s = lockstep(ecu, sim, 0.01, 0.0)
    us = lambda xs, q: float(np.percentile(np.asarray(xs) * 1e6, q)) if xs else float("nan")
    return {"upper_step_p50_us": us(upper_s, 50), "upper_step_p99_us": us(upper_s, 99),
            "stack_step_p50_us": us(stack_s, 50), "stack_step_p99_us": us(stack_s, 99),
            "node_tick_p50_us": us(tick_s, 50), "node_tick_p99_us": us(tick_s, 99)}


RUNS_DIR = Path(__file__).resolve().parent / "runs"  # every run's folder, kept to look into its faults


def realtime(quick: bool) -> dict:
    if RUNS_DIR.exists():
        shutil.rmtree(RUNS_DIR)
    runs = (2, 1) if quick else (20, 10)
    res = campaign(*runs, RUNS_DIR)
    for part in ("idle", "loaded"):  # keep the figures, not every run's record
        res[part]["per_run"] = _per_run_ranges(res[part]["per_run"])
    return res


def _per_run_ranges(rows: list[dict]) -> dict:
    keys = ("ecu_jitter_p99_ms", "ecu_overruns", "ecu_lateness_max_ms", "sim_wakes_per_s", "bus_load",
            "degraded_episodes")
    out = {}
    for k in keys:
        vals = [r[k] for r in rows if r.get(k) is not None]
        out[k] = [min(vals), max(vals)] if vals else None
    out["exit_status"] = sorted({r["exit_status"] for r in rows})
    return out


def main(argv: list[str]) -> None:
    quick = "--quick" in argv
    network = Network.load()
    results = {
        "sil": sil_speed(network, 20.0 if quick else 60.0, 1 if quick else 3),
        **{f"ecu_step_{name}": ecu_step(network, 20.0 if quick else 60.0, name) for name in REGISTRY},
        **({} if quick else {"calibrate": calibrate.main([])}),
        "realtime": realtime(quick),
        "xcp": xcp.main(["--runs", "1" if quick else "2"]),
    }
    for name, r in results.items():
        print(f"{name}:")
        for k, v in r.items():
            print(f"  {k:28s} {v:.4g}" if isinstance(v, float) else f"  {k:28s} {json.dumps(v)}")
    out = Path(__file__).resolve().parent / "results.json"
    out.write_text(json.dumps(results, indent=2))
    print(f"written to {out}")


if __name__ == "__main__":
    main(sys.argv[1:])
