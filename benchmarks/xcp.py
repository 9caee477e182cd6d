"""Does the XCP slave disturb the tick? Real-time runs with no master, a polling master, DAQ, and both.

Each run is ``acc-hil run`` of the default scenario as a user starts it; once it
prints its bus, a pyxcp master (:class:`calibration.xcp.session.XcpSession`)
attaches: *polling* reads five measurements with SHORT_UPLOAD as fast as the ECU
answers, *daq* measures every measurement variable at every tick (one DAQ list,
eight ODTs a tick), *both* does the two at once. Reported per mode: the ECU's
tick compute p50/p99, jitter p99 and overruns (from its ``ecu_stats.json``),
ECU faults, and what the master got (reads per second, DAQ samples per second).
``python -m benchmarks.xcp [--runs N]``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from a2l.layout import LAYOUT
from calibration.xcp import measure as measuring
from calibration.xcp.session import XcpSession
from dbc.bus import BusSpec

SCENARIO = "lead-sinusoidal-noisy"
POLLED = ["mode", "a_des_mps2", "gap_m", "d_err_m", "throttle_v"]
MODES = ("none", "polling", "daq", "both")
DURATION_S = 30.0   # the master's part of each 40 s run


def _master(spec: BusSpec, mode: str, run: subprocess.Popen) -> tuple[int, int, float]:
    """One master for the whole run (two would each take the other's answers): (reads, DAQ samples, seconds)."""
    daq = mode in ("daq", "both")
    policy = measuring.daq_policy(LAYOUT, [m.name for m in LAYOUT.measurements])[0] if daq else None
    reads = 0
    t0 = time.monotonic()
    with XcpSession(spec, timeout_s=2.0, policy=policy) as s:
        if policy is not None:
            s._call(policy.setup)
            s._call(policy.start)
        while run.poll() is None and time.monotonic() - t0 < DURATION_S:
            if mode in ("polling", "both"):
                s.read(POLLED)
                reads += len(POLLED)
            else:
                time.sleep(0.05)
        if policy is not None:
            s._call(policy.stop)
    return reads, len(policy.snapshot()[0]) if policy is not None else 0, time.monotonic() - t0


def one_run(mode: str, out: Path) -> dict:
    run = subprocess.Popen([sys.executable, "-m", "calibration", "run", "--scenario", SCENARIO, "--out", str(out),
                            "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    spec = BusSpec("embedded", run.stderr.readline().split("-c ")[1].split()[0])
    reads, samples, wall = _master(spec, mode, run) if mode != "none" else (0, 0, 1.0)
    run.communicate()
    stats = json.loads((out / "ecu_stats.json").read_text())
    summary = json.loads((out / "summary.json").read_text())
    tick = stats["tick"]
    return {"compute_p50_ms": tick["compute_p50_ms"], "compute_p99_ms": tick["compute_p99_ms"],
            "jitter_p99_ms": tick["jitter_p99_ms"], "overruns": tick["overruns"], "ticks": tick["ticks"],
            "ecu_faults": len(summary.get("faults", [])),
            "exit_status": run.returncode, "reads_per_s": reads / wall, "daq_samples_per_s": samples / wall,
            "xcp": stats.get("xcp")}


def main(argv: list[str]) -> dict:
    runs = int(argv[argv.index("--runs") + 1]) if "--runs" in argv else 2
    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(runs):
            for mode in MODES:   # interleaved, so that a slow hour of the host hits every mode alike
                r = one_run(mode, Path(tmp) / f"{mode}-{k}")
                rows = results.setdefault(mode, {"runs": []})["runs"]
                rows.append(r)
                print(f"xcp bench {mode:8s} run {k + 1}: compute p99 {r['compute_p99_ms']:.3f} ms, jitter p99 "
                      f"{r['jitter_p99_ms']:.3f} ms, overruns {r['overruns']}, faults {r['ecu_faults']}, reads/s "
                      f"{r['reads_per_s']:.0f}, DAQ samples/s {r['daq_samples_per_s']:.1f}", flush=True)
    for mode, res in results.items():
        rows = res.pop("runs")
        for key in ("compute_p50_ms", "compute_p99_ms", "jitter_p99_ms", "overruns", "ecu_faults", "reads_per_s",
                    "daq_samples_per_s"):
            vals = np.asarray([r[key] for r in rows], dtype=float)
            res[key] = [float(vals.min()), float(vals.max())]
        res["exit_status"] = sorted({r["exit_status"] for r in rows})
    return results


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1:]), indent=2))
