"""Shared fixtures: the real network, and SIL runs with their summary."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from acc_ecu.params import EcuParams
from calibration.sil import run_sil
from calibration.summary import ecu_series, summarize
from dbc import Network
from vehicle_sim import scenario as scenarios
from vehicle_sim.vehicle import VehicleParams

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def network() -> Network:
    return Network.load()


def sil_summary(network: Network, sc, params: EcuParams | None = None, tick_s: float = 0.01):
    """Run a scenario (name or Scenario) in SIL; return (summary, run data)."""
    if isinstance(sc, str):
        sc = scenarios.load(sc)
    params = params or EcuParams()
    data = run_sil(sc, params, VehicleParams(), tick_s, network)
    series = ecu_series(data.frames, network, data.truth_meta["t0_epoch"])
    return summarize(sc.name, params.controller, data.truth, data.truth_meta, series, len(data.frames), data.tick), data


def acc_hil(*args: str, cwd: Path | None = None, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """`acc-hil` in a real subprocess (as `python -m calibration`, the same entry point)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run([sys.executable, "-m", "calibration", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=timeout, env=env)


def flood(bus, seconds: float, frame_id: int = 0x001) -> tuple[float, float, int]:
    """Send ``frame_id`` back to back for ``seconds``, as a babbling node does: (start, end epoch, frames sent)."""
    import can
    import time
    t_start = time.time()
    n = 0
    while time.time() - t_start < seconds:
        bus.send(can.Message(arbitration_id=frame_id, data=bytes(8), is_extended_id=False))
        n += 1
    return t_start, time.time(), n


def write_scenario(path: Path, body: str) -> Path:
    path.write_text(body)
    return path


FOLLOW_TOML = """
name = "test-follow"
duration_s = {duration}
[ego]
initial_speed_mps = 15.0
set_speed_mps = 25.0
time_gap_s = 1.5
engaged = true
[[targets]]
initial_gap_m = {gap}
lane = 0
speed_t_s = [0.0, 3.0, 5.0]
speed_mps = [15.0, 15.0, {lead_end}]
[sensors]
noise = {noise}
seed = 3
"""


# Ego engaged at 20 m/s (set speed 30) behind one lead whose speed may swing, sensor noise on.
LEAD_AHEAD_TOML = """
name = "lead-ahead"
duration_s = {duration}
[ego]
initial_speed_mps = 20.0
set_speed_mps = 30.0
time_gap_s = 1.5
engaged = true
[[targets]]
initial_gap_m = {gap}
lane = 0
speed_t_s = [0.0]
speed_mps = [{lead}]
speed_sine_amplitude_mps = {amplitude}
speed_sine_period_s = 20.0
[sensors]
noise = true
seed = 11
"""


def lead_ahead_scenario(tmp_path: Path, duration: float, gap: float, lead: float, amplitude: float = 0.0):
    """LEAD_AHEAD_TOML written to tmp_path and loaded."""
    p = tmp_path / f"lead-ahead-{duration:.0f}-{gap:.0f}.toml"
    p.write_text(LEAD_AHEAD_TOML.format(duration=duration, gap=gap, lead=lead, amplitude=amplitude))
    return scenarios.load(p)


def follow_scenario(tmp_path: Path, **kw):
    """FOLLOW_TOML written to tmp_path and loaded; defaults: 40 s, 40 m gap, lead holds 15 m/s, no noise."""
    p = tmp_path / "follow.toml"
    p.write_text(FOLLOW_TOML.format(**{"duration": 40.0, "gap": 40.0, "lead_end": 15.0, "noise": "false", **kw}))
    return scenarios.load(p)
