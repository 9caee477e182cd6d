"""Issue 4's acceptance in SIL with sensor noise: Table 3, the report's cut-in test, stop & go, AEB, ISO 15622."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from acc_ecu.params import EcuParams
from acc_ecu.signals import FaultReason, Mode
from calibration.summary import Series, ecu_series, fault_count, following_errors
from conftest import lead_ahead_scenario, sil_summary
from vehicle_sim import scenario as scenarios

TABLE3 = scenarios.table3_names()
G = 9.80665


@pytest.mark.parametrize("name", TABLE3)
def test_every_table3_scenario_is_safe_clean_and_within_iso15622(network, name):
    s, _ = sil_summary(network, name)
    assert not s["collision"], s
    assert s["actuator_overlap_ticks"] == 0
    # Bounded switching: one entry into following, plus standstill and back in stop & go (measured 0-2).
    assert s["mode_switches"] <= 3, s["mode_switches"]
    iso = s["iso15622"]
    assert iso["decel_ok"] and iso["jerk_ok"] and iso["time_gap_ok"], iso
    assert s["fault_count"] == 0
    if name != "lead-brakes-hard-72kph":
        assert s["aeb_count"] == 0 and s["fcw_count"] == 0, name  # comfort ACC copes without the safety layer


def test_fault_count_counts_faults_after_the_start_up_wait():
    F, C, M, S, N = Mode.FAULT, Mode.CRUISE, FaultReason.INPUT_MISSING, FaultReason.INPUT_STALE, FaultReason.NONE
    mode = np.array([F, F, C, C, F, F, C, F, C])
    reason = np.array([M, M, N, N, S, S, N, M, N])
    assert fault_count(Series(np.arange(mode.size) * 0.01, {"Mode": mode, "FaultReason": reason})) == 2


def test_cut_in_at_40kph_while_cruising_at_30kph_settles_as_in_the_vehicle_test(network):
    """The report's vehicle test: distance error within about 0.8 m, relative speed 0-2 m/s, acceleration
    around 0, no overlap.

    The lead appears 8-11 m ahead, 2.8 m/s faster, while ego accelerates toward its 50 km/h set speed:
    speed control holds speed while the lead opens the gap, so there is no braking at all (measured:
    -0.45 m/s^2 at worst, coasting). Accelerating toward the set speed instead, distance control had
    to brake at 1.9 m/s^2 to open the gap again.
    """
    s, data = sil_summary(network, "cut-in-30kph-lead-40kph")
    ser = ecu_series(data.frames, network, data.truth_meta["t0_epoch"])
    status = ser["ACC_STATUS"]
    assert not (ser["ACC_BRAKE"].values["BrakeActive"] > 0.5).any()
    assert s["min_accel_mps2"] > -0.6
    d_err, v_rel = following_errors(data.truth, status)
    t = data.truth["t_s"]
    settled = t > 10.0
    assert np.isfinite(d_err[settled]).all()  # following throughout
    assert np.abs(d_err[settled]).max() <= 1.0
    assert v_rel[settled].min() >= -0.1 and v_rel[settled].max() <= 2.0
    assert s["actuator_overlap_ticks"] == 0


def test_the_emergency_brake_avoids_a_lead_braking_at_4mps2(network):
    s, data = sil_summary(network, "lead-brakes-hard-72kph")
    assert not s["collision"] and s["min_gap_m"] > 1.0, s
    assert s["fcw_count"] >= 1 and s["aeb_count"] >= 1
    assert s["min_accel_mps2"] < -0.25 * G  # beyond the comfort envelope: only the AEB may
    ser = ecu_series(data.frames, network, data.truth_meta["t0_epoch"])
    fcw, aeb = ser["ACC_STATUS"], ser["ACC_BRAKE"]
    first_fcw = fcw.t_s[np.argmax(fcw.values["FCW"] > 0.5)]
    first_aeb = aeb.t_s[np.argmax(aeb.values["EmergencyBrake"] > 0.5)]
    assert first_fcw < first_aeb  # the driver is warned first


def test_without_the_emergency_brake_comfort_acc_alone_would_collide(network):
    """The AEB test above is not vacuous: the same scenario with AEB all but off ends in a collision."""
    p = EcuParams()
    p = dataclasses.replace(p, safety=dataclasses.replace(p.safety, aeb_ttc_s=0.3))
    s, _ = sil_summary(network, "lead-brakes-hard-72kph", p)
    assert s["collision"] or s["min_gap_m"] < 1.0


def _speed_between(data, t0, t1):
    t = data.truth["t_s"]
    return data.truth["ego_speed_mps"][(t >= t0) & (t <= t1)]


def test_stop_and_go_resumes_by_itself_after_a_short_stop(network):
    s, data = sil_summary(network, "stop-and-go-30kph")
    status = ecu_series(data.frames, network, data.truth_meta["t0_epoch"])["ACC_STATUS"]
    stood = status.t_s[status.values["Mode"] == Mode.STANDSTILL]
    assert stood.size and stood[-1] - stood[0] < EcuParams().modes.auto_resume_s
    assert s["final_speed_mps"] > 7.5 and s["mode_switches"] == 2  # FOLLOW -> STANDSTILL -> FOLLOW


def test_after_a_long_stop_the_car_waits_for_the_drivers_resume(network):
    """Lead stands 16-26 s and drives off; the driver presses resume at 28 s."""
    s, data = sil_summary(network, "stop-and-go-40kph")
    assert _speed_between(data, 20.0, 28.0).max() < 0.1  # held, although the lead left at 26 s
    assert _speed_between(data, 30.0, 31.0).min() > 0.5  # and off after the resume
    assert s["final_speed_mps"] > 10.0 and not s["collision"]


@pytest.mark.parametrize("gap, lead", [(35.0, 20.0), (150.0, 14.0)])
def test_mode_switches_do_not_grow_with_time(network, tmp_path, gap, lead):
    """Steady following, and an approach from 150 m: the count after 120 s equals the count after 60 s.

    Measured: 0 in steady following; 1 on the approach (the entry; with the approach bound the gap
    no longer undershoots, which took the velocity criterion once more and made 3).
    """
    counts = []
    for duration in (60.0, 120.0):
        s, _ = sil_summary(network, lead_ahead_scenario(tmp_path, duration, gap, lead, amplitude=3.0))
        assert not s["collision"] and s["actuator_overlap_ticks"] == 0
        counts.append(s["mode_switches"])
    assert counts[0] == counts[1] <= 2, counts
