"""Closed-loop SIL: the ECU and the simulator through the real codec, judged on ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from acc_ecu.signals import Mode
from conftest import follow_scenario, sil_summary
from test_scenarios import TABLE3_AND_FIG20
from vehicle_sim import scenario as scenarios


def test_steady_following_settles_to_the_desired_gap(network, tmp_path):
    # Start 12.5 m farther back than desired (d_des = 1.5 * 15 + 5 = 27.5 m); the lead holds 15 m/s.
    s, data = sil_summary(network, follow_scenario(tmp_path, gap=40.0))
    t, gap, v = data.truth["t_s"], data.truth["gap_m"], data.truth["ego_speed_mps"]
    late = t > 30.0
    d_des = 1.5 * v[late] + 5.0
    assert np.max(np.abs(gap[late] - d_des)) < 0.3
    assert np.max(np.abs(v[late] - 15.0)) < 0.05
    assert not s["collision"] and s["actuator_overlap_ticks"] == 0


def test_following_recovers_after_a_lead_speed_step(network, tmp_path):
    # Lead steps down 15 -> 10 m/s within 2 s; the distance error stays bounded and settles again.
    s, data = sil_summary(network, follow_scenario(tmp_path, gap=27.5, lead_end=10.0, noise="true"))
    t, gap, v = data.truth["t_s"], data.truth["gap_m"], data.truth["ego_speed_mps"]
    err = gap - (1.5 * v + 5.0)
    assert np.max(np.abs(err)) < 3.0
    assert np.max(np.abs(err[t > 30.0])) < 0.5
    assert s["min_accel_mps2"] >= -0.25 * 9.80665 - 0.3  # the comfort envelope, plus actuator lag
    assert s["mode_switches"] == 0  # followed throughout


@pytest.mark.parametrize("name", ["cruise-30kph", "cruise-60kph"])
def test_cruise_holds_the_set_speed(network, name):
    sc = scenarios.load(name)
    s, data = sil_summary(network, sc)
    t, v = data.truth["t_s"], data.truth["ego_speed_mps"]
    assert np.max(np.abs(v[t > 20.0] - sc.ego.set_speed_mps)) < 0.15
    assert s["max_accel_mps2"] <= 0.25 * 9.80665
    assert s["mode_switches"] == 0 and s["rms_distance_error_m"] is None


@pytest.mark.parametrize("name", TABLE3_AND_FIG20)
def test_report_scenarios_end_without_collision(network, name):
    s, _ = sil_summary(network, name)
    assert not s["collision"], s
    assert s["min_gap_m"] is None or s["min_gap_m"] > 2.0
    assert s["actuator_overlap_ticks"] == 0
    assert s["tick"]["ticks"] >= 100 * s["duration_s"]


def test_lead_brakes_to_stop_ends_stopped_behind_it(network):
    s, data = sil_summary(network, "lead-brakes-to-stop-40kph")
    assert s["final_speed_mps"] < 0.05
    assert 3.0 < data.truth["gap_m"][-1] < 7.0  # about d0 = 5 m
    assert s["mode_switches"] <= 2  # follow -> standstill, no chatter at the stop


def test_cut_out_returns_to_cruise_at_the_set_speed(network):
    sc = scenarios.load("cut-out-30kph-to-40kph")
    s, _ = sil_summary(network, sc)
    assert abs(s["final_speed_mps"] - sc.ego.set_speed_mps) < 0.2
    assert s["mode_switches"] == 1  # follow -> cruise


def test_noise_is_seeded_and_deterministic(network):
    a, da = sil_summary(network, "lead-sinusoidal-noisy")
    b, db = sil_summary(network, "lead-sinusoidal-noisy")
    assert np.array_equal(da.truth["ego_speed_mps"], db.truth["ego_speed_mps"])
    ideal, di = sil_summary(network, "lead-sinusoidal-ideal")
    assert not np.array_equal(da.truth["ego_accel_mps2"], di.truth["ego_accel_mps2"])


DRIVER_TOML = """
name = "driver-events"
duration_s = 40.0
[ego]
initial_speed_mps = 15.0
set_speed_mps = 20.0
time_gap_s = 1.5
[[targets]]
initial_gap_m = 27.5
lane = 0
speed_t_s = [0.0]
speed_mps = [15.0]
[[driver_events]]
at_s = 8.0
action = "time_gap"
value = 2.5
[[driver_events]]
at_s = 20.0
action = "cancel"
[[driver_events]]
at_s = 26.0
action = "resume"
[[driver_events]]
at_s = 33.0
action = "brake_pedal"
duration_s = 0.5
[sensors]
noise = false
"""


def test_driver_time_gap_cancel_resume_and_brake_pedal(network, tmp_path):
    p = tmp_path / "d.toml"
    p.write_text(DRIVER_TOML)
    from calibration.summary import ecu_series
    s, data = sil_summary(network, scenarios.load(p))
    ser = ecu_series(data.frames, network, data.truth_meta["t0_epoch"])
    st, thr = ser["ACC_STATUS"], ser["ACC_THROTTLE"]
    mode = lambda t: st.at(np.array([t]), "Mode")[0]
    t, gap, v = data.truth["t_s"], data.truth["gap_m"], data.truth["ego_speed_mps"]
    at = lambda x: int(np.searchsorted(t, x))
    assert mode(7.0) == Mode.FOLLOW
    assert gap[at(19.5)] == pytest.approx(2.5 * 15.0 + 5.0, abs=1.0)  # the longer time gap was taken up
    assert mode(21.0) == Mode.STANDBY and mode(25.0) == Mode.STANDBY  # cancelled
    assert thr.at(np.array([24.0]), "ThrottleActive")[0] == 0  # nothing commanded while off
    assert v[at(25.9)] < v[at(20.0)]  # coasting
    assert mode(28.0) in (Mode.CRUISE, Mode.FOLLOW)  # resumed (speed control while the gap exceeds d_desire)
    assert mode(34.0) == Mode.STANDBY  # the brake pedal cancels
    assert not s["collision"]


def test_accel_pedal_overrides_while_pressed(network, tmp_path):
    p = tmp_path / "a.toml"
    p.write_text(DRIVER_TOML.split("[[driver_events]]")[0]
                 + '[[driver_events]]\nat_s = 10.0\naction = "accel_pedal"\nvalue = 40.0\nduration_s = 3.0\n'
                 + "[sensors]\nnoise = false\n")
    s, data = sil_summary(network, scenarios.load(p))
    t, v = data.truth["t_s"], data.truth["ego_speed_mps"]
    at = lambda x: int(np.searchsorted(t, x))
    assert v[at(13.0)] > v[at(10.0)] + 1.0  # the driver accelerates past the ACC's choice
    assert abs(v[-1] - 15.0) < 0.1 and not s["collision"]  # and ACC takes over again afterwards


def test_a_20_ms_tick_follows_too(network, tmp_path):
    s, data = sil_summary(network, follow_scenario(tmp_path, gap=35.0), tick_s=0.02)
    t, gap, v = data.truth["t_s"], data.truth["gap_m"], data.truth["ego_speed_mps"]
    assert s["tick"]["ticks"] == pytest.approx(50 * s["duration_s"], abs=2)
    assert np.max(np.abs(gap[t > 30.0] - (1.5 * v[t > 30.0] + 5.0))) < 0.3


def test_cut_ins_switch_from_cruise_to_following(network):
    for name in ("cut-in-30kph-lead-40kph", "cut-in-40kph-lead-30kph", "cut-in-50kph-lead-40kph"):
        s, data = sil_summary(network, name)
        assert s["mode_switches"] == 1 and s["following_s"] > 20.0, name
        assert not s["collision"]


@pytest.mark.parametrize("controller", ["pid", "lqr", "lqg", "alqg", "mpc", "qlearn", "robust"])
@pytest.mark.parametrize("name", ["lead-brakes-to-stop-40kph", "stop-and-go-30kph", "cut-in-40kph-lead-30kph"])
def test_every_controller_handles_braking_stop_and_go_and_cut_in(network, controller, name):
    import dataclasses
    from acc_ecu.params import EcuParams
    s, _ = sil_summary(network, name, dataclasses.replace(EcuParams(), controller=controller))
    # Measured minimum gaps: beyond 4 m for all but robust, the slowest, which comes to 1.5 m of
    # the lead stopped ahead (d0 = 5 m): the report's reason for rejecting it.
    assert not s["collision"] and s["min_gap_m"] > 1.0, s
    assert s["actuator_overlap_ticks"] == 0
    if name.startswith("stop-and-go"):
        assert s["final_speed_mps"] > 7.0  # drove off again behind the lead


CUT_IN_WHILE_FOLLOWING = """
name = "cut-in-while-following"
duration_s = 35.0
[ego]
initial_speed_mps = 15.0
set_speed_mps = 25.0
time_gap_s = 1.5
[[targets]]
initial_gap_m = 27.5
lane = 0
speed_t_s = [0.0]
speed_mps = [15.0]
[[targets]]
initial_gap_m = 20.0
lane = 1
speed_t_s = [0.0]
speed_mps = [14.0]
lane_change_at_s = 5.0
lane_change_to = 0
[[driver_events]]
at_s = 15.0
action = "time_gap"
value = 2.5
[sensors]
noise = true
seed = 5
"""


@pytest.mark.parametrize("controller", ["pid", "lqr", "lqg", "alqg", "mpc", "qlearn", "robust"])
def test_a_new_target_and_a_new_time_gap_restart_the_controller(network, tmp_path, controller):
    """A car cuts in 6 m inside the desired gap while following, later the driver lengthens the gap."""
    import dataclasses
    from acc_ecu.params import EcuParams
    p = tmp_path / "c.toml"
    p.write_text(CUT_IN_WHILE_FOLLOWING)
    s, data = sil_summary(network, scenarios.load(p), dataclasses.replace(EcuParams(), controller=controller))
    t, a, gap, v = (data.truth[k] for k in ("t_s", "ego_accel_mps2", "gap_m", "ego_speed_mps"))
    # Measured: every controller brakes at -2.5 to -2.7 m/s^2 within 3 s (an estimator still tuned to the
    # old target, as without the restart, reached only -1.4 (alqg) and -1.7 (lqg)), and takes up the 2.5 s gap by 32 s.
    assert a[(t > 5.0) & (t < 8.0)].min() < -2.0
    assert not s["collision"] and s["min_gap_m"] > 10.0
    late = t > 32.0
    assert np.max(np.abs(gap[late] - (2.5 * v[late] + 5.0))) < 0.5
