"""The fault campaign, case by case in deterministic SIL: detection where expected, and a safe outcome.

The scenario follows a lead at 15 m/s that brakes to 7 m/s from 6 s to 9 s; every
fault begins at 6.5 s, while it brakes, so that a frozen speed or a frozen moving
object matters and a handover happens in a situation that needs the driver.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from acc_ecu.params import EcuParams
from calibration.faults import cases, expectation, run_case
from conftest import acc_hil
from dbc import Network
from dbc.e2e import timeout_s
from vehicle_sim.vehicle import VehicleParams

AT_S = 6.5
SCENARIO = """
name = "fault-bed"
description = "following at 15 m/s; the lead brakes to 7 m/s from 6 s to 9 s"
duration_s = 12.0
[ego]
initial_speed_mps = 15.0
set_speed_mps = 25.0
time_gap_s = 1.5
engaged = true
[[targets]]
initial_gap_m = 27.5
lane = 0
speed_t_s = [0.0, 6.0, 9.0]
speed_mps = [15.0, 15.0, 7.0]
[sensors]
noise = true
seed = 5
"""
NET = Network.load()
CASES = {spec.label: spec for spec in cases(NET, AT_S)}


@pytest.fixture(scope="module")
def bed(tmp_path_factory):
    p = tmp_path_factory.mktemp("faults") / "bed.toml"
    p.write_text(SCENARIO)
    return str(p)


def test_the_campaign_covers_every_frame_and_kind():
    assert len(CASES) == len(NET.names) * 9 + 3
    assert {"babble", "ecu-silent", "sensors-silent", "ACC_BRAKE/second-sender", "RADAR_OBJ_4/frozen-data"} <= set(CASES)


@pytest.mark.parametrize("label", list(CASES))
def test_case_is_detected_where_expected_and_ends_safely(network, bed, label):
    spec = CASES[label]
    r = run_case(spec, bed, EcuParams(), VehicleParams(), 0.01, None, network)
    assert not r["collision"], r
    assert r["verdict"] == "pass", r
    expect = expectation(spec)
    if r["detection_required"]:
        assert r["detected"] and r["time_to_safe_state_s"] is not None, r
    if not expect.fault_allowed:
        assert r["ecu_fault"] is None and r["actuator_fallback_s"] is None, r
    cycle = NET.cycle_time_s(spec.frame) if spec.frame else 0.01
    if spec.kind in ("lost", "drop-burst"):  # the timeout (3 cycles, at least 100 ms) plus the receiver's tick
        assert r["time_to_detect_s"] <= timeout_s(cycle, EcuParams().supervision) + 0.021, r
    if spec.kind in ("bad-crc", "frozen", "out-of-range", "second-sender"):  # within a few cycles
        assert r["time_to_detect_s"] <= 4 * cycle + 0.021, r
    if spec.kind == "babble":
        assert r["bus_recovery_s"] is not None and r["bus_recovery_s"] <= 0.1, r


def test_frozen_data_of_moving_things_is_required_to_be_seen(network, bed):
    """The bed makes the frozen values matter: the car slows (speed), the lead closes in (radar slot 1)."""
    for label in ("VEHICLE_STATE/frozen-data", "WHEEL_SPEEDS/frozen-data", "RADAR_OBJ_1/frozen-data"):
        r = run_case(CASES[label], bed, EcuParams(), VehicleParams(), 0.01, None, network)
        assert r["detection_required"] and r["detected"] and r["ecu_fault"].startswith("IMPLAUSIBLE"), r


def test_a_spoofed_brake_is_never_applied_and_the_ecu_names_the_conflict(network, bed):
    from calibration.inject import Injector
    from calibration.sil import lockstep
    from acc_ecu.node import EcuNode
    from vehicle_sim import scenario as scenarios
    from vehicle_sim.node import SimNode
    ecu = EcuNode(network, EcuParams(), 0.01)
    sim = SimNode(network, scenarios.load(bed), VehicleParams())
    lockstep(ecu, sim, 0.01, 0.0, injector=Injector(network, (CASES["ACC_BRAKE/second-sender"],)))
    truth, _ = sim.truth()
    during = (truth["t_s"] >= AT_S) & (truth["t_s"] < AT_S + 2.0)
    assert truth["brake_cmd_bar"][during].max() < 100.0  # the spoof asked for 150 bar
    assert any(v.fault.name == "ID_CONFLICT" for v in ecu.verdicts)


def test_faults_command_writes_table_json_and_report(tmp_path, bed):
    out = tmp_path / "camp"
    r = acc_hil("faults", "--scenario", bed, "--at", str(AT_S), "--case", "VEHICLE_STATE/lost", "--case", "babble",
                "--out", str(out), "--json", timeout=300)
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    assert data["cases"] and len(data["cases"]) == 2 and data["complete"]
    assert {p.name for p in out.iterdir()} == {"faults.json", "faults.md", "faults.html"}
    assert "2 cases over 1 scenario(s)" in r.stderr
    html = (out / "faults.html").read_text()
    assert "<table>" in html and "http" not in html  # self-contained


def test_faults_command_refuses_bad_input(tmp_path, bed):
    r = acc_hil("faults", "--scenario", bed, "--case", "NOPE/nothing", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "no case matches" in r.stderr and not (tmp_path / "o").exists()
    r = acc_hil("faults", "--scenario", bed, "--at", "50", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "outside scenario" in r.stderr


def test_ctrl_c_keeps_the_cases_done_so_far(tmp_path, bed):
    out = tmp_path / "camp"
    proc = subprocess.Popen([sys.executable, "-m", "calibration", "faults", "--scenario", bed, "--at", str(AT_S),
                             "--out", str(out), "--workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(12.0)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    data = json.loads((out / "faults.json").read_text())
    assert data["complete"] is False and 0 < len(data["cases"]) < len(CASES)
    assert "interrupted after" in err and "Traceback" not in err
