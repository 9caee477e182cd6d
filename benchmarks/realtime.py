"""Real time, measured over many runs: fault rate with every fault attributed, host stalls, gaps, latency, CPU.

``runs_idle`` real-time runs of the default scenario one after the other, then
``runs_loaded`` with one CPU-bound process pinned to the last core, each as a
user starts it (``acc-hil run``), and a stall detector (:mod:`benchmarks.stalls`)
beside all of them. Each ECU fault is attributed to what was held up in the
window before it: the whole host (the stall detector saw it), the simulator
(its own late wakes: the sender), the bus server (its late hand-overs: the
relay), the ECU (its late ticks), or nothing found.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

from embedded_bus.stats import Histogram

SCENARIO = "lead-sinusoidal-noisy"
WINDOW_BEFORE_S = 0.2  # a fault's cause lies in the timeout before it, and some margin


def _run(out: Path, scenario: str) -> dict:
    r = subprocess.run([sys.executable, "-m", "calibration", "run", "--scenario", scenario, "--out", str(out),
                        "--json"], capture_output=True, text=True)
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
    return {"exit_status": r.returncode, "summary": summary, "out": out,
            **{k: json.loads((out / f"{k}.json").read_text()) for k in ("ecu_stats", "sim_stats", "bus_stats")
               if (out / f"{k}.json").exists()}}


def _hog() -> subprocess.Popen:
    """One CPU-bound process on the last core (all of it, if the machine has one)."""
    core = max(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 0
    code = f"import os\ntry: os.sched_setaffinity(0, {{{core}}})\nexcept Exception: pass\nwhile True: pass\n"
    return subprocess.Popen([sys.executable, "-c", code])


def _overlaps(events: list[tuple[float, float]], t0: float, t1: float) -> bool:
    """Any (start epoch, duration) episode overlapping [t0, t1]?"""
    return any(s <= t1 and s + d >= t0 for s, d in events)


def _attribute(fault_epoch: float, stalls, sim_late, bus_late, ecu_late) -> str:
    t0, t1 = fault_epoch - WINDOW_BEFORE_S, fault_epoch
    if _overlaps(stalls, t0, t1):
        return "host stall"
    if _overlaps(sim_late, t0, t1):
        return "sender (simulator held up)"
    if _overlaps(bus_late, t0, t1):
        return "relay (bus server held up)"
    if _overlaps(ecu_late, t0, t1):
        return "receiver (ECU held up)"
    return "unexplained"


def _episodes(items: list[dict], start_key: str, ms_key: str) -> list[tuple[float, float]]:
    return [(x[start_key], x[ms_key] / 1e3) for x in items]


def analyse(runs: list[dict], stalls: list[tuple[float, float]]) -> dict:
    relay = Histogram()
    largest: list[dict] = []
    worst_gap: dict[str, float] = {}
    cpu: dict[str, list[float]] = {}
    faults, per_run = [], []
    for r in runs:
        s = r["summary"]
        if not s:
            per_run.append({"run": r["out"].name, "exit_status": r["exit_status"], "error": "no summary"})
            continue
        bus = s.get("bus") or {}
        if "relay_histogram" in bus:
            relay.merge(Histogram.from_json(bus["relay_histogram"]))
            largest += bus.get("relay_largest", [])
        for fid, gap in (bus.get("max_gap_ms") or {}).items():
            worst_gap[fid] = max(worst_gap.get(fid, 0.0), gap)
        for name, u in (s.get("supervision") or {}).get("processes", {}).items():
            cpu.setdefault(name, []).append(u["cpu_fraction"])
        sim_late = _episodes(r.get("sim_stats", {}).get("loop", {}).get("late_wakes", []), "epoch_s", "late_ms")
        bus_late = _episodes(r.get("bus_stats", {}).get("late_wakes", []), "epoch_s", "late_ms")
        ecu_late = _episodes(r.get("ecu_stats", {}).get("late_ticks", []), "epoch_s", "late_ms")
        t0 = _t0(r)
        for f in s.get("faults", []):
            epoch = t0 + f["t_s"]
            faults.append({"run": r["out"].name, "t_s": f["t_s"], "reason": f["reason"], "source": f["source"],
                           "cause": _attribute(epoch, stalls, sim_late, bus_late, ecu_late)})
        tick = s.get("tick") or {}
        per_run.append({"run": r["out"].name, "exit_status": r["exit_status"], "faults": len(s.get("faults", [])),
                        "degraded_episodes": s.get("degraded", {}).get("episodes"),
                        "ecu_jitter_p99_ms": tick.get("jitter_p99_ms"), "ecu_overruns": tick.get("overruns"),
                        "ecu_lateness_max_ms": tick.get("lateness_max_ms"),
                        "sim_wakes_per_s": r.get("sim_stats", {}).get("loop", {}).get("wakes_per_s"),
                        "bus_load": bus.get("load_mean")})
    outside = Histogram.from_json(relay.to_json())
    in_stall = [x for x in largest if _overlaps(stalls, x["epoch_s"] - x["ms"] / 1e3, x["epoch_s"])]
    for x in in_stall:
        outside.remove(x["ms"] / 1e3)
    return {"runs": len(runs), "runs_with_faults": sum(1 for p in per_run if p.get("faults")),
            "faults": faults, "host_stalls": {"count": len(stalls), "max_ms": max((d for _, d in stalls),
                                                                                 default=0.0) * 1e3},
            "worst_gap_ms_per_id": dict(sorted(worst_gap.items())),
            "relay_latency": relay.summary_ms(), "relay_latency_outside_stalls": outside.summary_ms(),
            "cpu_fraction_mean": {k: sum(v) / len(v) for k, v in cpu.items()}, "per_run": per_run}


def _t0(r: dict) -> float:
    """The simulator's t = 0 in epoch seconds (faults are timed from it)."""
    import numpy as np
    truth = r["out"] / "truth.npz"
    if not truth.exists():
        return 0.0
    with np.load(truth) as z:
        return json.loads(str(z["meta"]))["t0_epoch"]


def campaign(runs_idle: int, runs_loaded: int, out_dir: Path, scenario: str = SCENARIO, progress=None) -> dict:
    out_dir.mkdir(parents=True, exist_ok=True)
    stall_file = out_dir / "stalls.json"
    probe = subprocess.Popen([sys.executable, "-m", "benchmarks.stalls", str(stall_file)])
    results: dict[str, list[dict]] = {"idle": [], "loaded": []}
    try:
        for k in range(runs_idle):
            results["idle"].append(_run(out_dir / f"idle-{k:02d}", scenario))
            progress and progress()
        hog = _hog()
        try:
            for k in range(runs_loaded):
                results["loaded"].append(_run(out_dir / f"loaded-{k:02d}", scenario))
                progress and progress()
        finally:
            hog.kill()
            hog.wait()
    finally:
        probe.terminate()
        probe.wait(10)
    data = json.loads(stall_file.read_text())
    stalls = [(s["epoch_s"], s["gap_ms"] / 1e3) for s in data["stalls"]]
    return {"scenario": scenario, "stall_probe_wall_s": data["wall_s"],
            "idle": analyse(results["idle"], stalls), "loaded": analyse(results["loaded"], stalls)}


if __name__ == "__main__":
    n_idle, n_loaded = (int(a) for a in sys.argv[1:3])
    t = time.monotonic()
    res = campaign(n_idle, n_loaded, Path(sys.argv[3]))
    print(json.dumps(res, indent=2))
    print(f"{time.monotonic() - t:.0f} s", file=sys.stderr)
