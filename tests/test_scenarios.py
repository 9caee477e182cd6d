"""Scenario files: every built-in loads; every kind of bad file is refused with its key."""

from __future__ import annotations

import pytest

from hilbase.errors import UserError
from vehicle_sim import scenario as scenarios
from vehicle_sim.world import LANE_WIDTH_M, target_trajectories

TABLE3_AND_FIG20 = ["cruise-30kph", "cruise-40kph", "cruise-50kph", "cruise-60kph",
                    "cut-in-30kph-lead-40kph", "cut-in-40kph-lead-30kph", "cut-in-50kph-lead-40kph",
                    "lead-brakes-to-stop-30kph", "lead-brakes-to-stop-40kph",
                    "stop-and-go-30kph", "stop-and-go-40kph",
                    "cut-out-30kph-to-40kph", "cut-out-40kph-to-50kph",
                    "lead-sinusoidal-ideal", "lead-sinusoidal-noisy"]

GOOD = """
name = "t"
duration_s = 10.0
[ego]
initial_speed_mps = 11.1
set_speed_mps = 13.9
time_gap_s = 1.5
[[targets]]
initial_gap_m = 25.0
lane = 0
speed_t_s = [0.0, 5.0]
speed_mps = [11.1, 0.0]
lane_change_at_s = 2.0
lane_change_to = 1
[[driver_events]]
at_s = 4.0
action = "cancel"
[[driver_events]]
at_s = 1.0
action = "set_speed"
value = 12.0
"""


def test_every_report_scenario_is_built_in():
    assert set(TABLE3_AND_FIG20) <= set(scenarios.builtin_names())
    for name in scenarios.builtin_names():
        sc = scenarios.load(name)
        assert sc.name == name and sc.description and sc.duration_s > 0


def test_good_file_parses_and_trajectories_follow_the_profiles(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(GOOD)
    sc = scenarios.load(p)
    assert [e.action for e in sc.driver_events] == ["set_speed", "cancel"]  # sorted by time
    assert sc.noise is True and sc.seed == 1 and sc.ego.engaged is True
    dt = 0.001
    tr = target_trajectories(sc, dt, int(sc.duration_s / dt) + 1)
    at = lambda t: int(round(t / dt))
    assert tr.v_mps[0, at(2.5)] == pytest.approx(5.55)
    assert tr.v_mps[0, at(9.0)] == 0.0  # held at the end
    # Position integrates speed: 25 m + the area under the ramp from 11.1 m/s to 0 over 5 s.
    assert tr.x_m[0, at(9.0)] == pytest.approx(25.0 + 0.5 * 11.1 * 5.0, abs=1e-3)
    # Lane change to +1 (left) from 2 s over the default 2 s, half-way at 3 s.
    assert tr.y_m[0, at(1.0)] == 0.0
    assert tr.y_m[0, at(3.0)] == pytest.approx(0.5 * LANE_WIDTH_M)
    assert tr.y_m[0, at(9.0)] == pytest.approx(LANE_WIDTH_M)


def test_sinusoidal_speed_and_sensor_noise_settings(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(GOOD.replace("lane_change_at_s = 2.0\nlane_change_to = 1\n",
                              "speed_sine_amplitude_mps = 2.0\nspeed_sine_period_s = 8.0\n")
                 .replace("speed_mps = [11.1, 0.0]", "speed_mps = [11.1, 11.1]")
                 + "[sensors]\nseed = 9\nradar_range_m = 0.5\n")
    sc = scenarios.load(p)
    tr = target_trajectories(sc, 0.001, 10001)
    assert tr.v_mps[0, 2000] == pytest.approx(11.1 + 2.0)  # a quarter period in
    assert sc.sensor_noise.radar_range_m == 0.5 and sc.seed == 9
    p.write_text(GOOD + "[sensors]\nradar_range_m = -0.5\n")
    with pytest.raises(UserError, match=r"sensors\.radar_range_m"):
        scenarios.load(p)


@pytest.mark.parametrize("events, message", [
    ('[[driver_events]]\nat_s = 0.2\naction = "set"', "after the press of Set at t = 0"),
    ('[[driver_events]]\nat_s = 4.1\naction = "cancel"', "after the 'cancel' at 4.0 s"),
])
def test_presses_of_one_button_closer_than_a_press_are_refused(tmp_path, events, message):
    p = tmp_path / "bad.toml"
    p.write_text(GOOD + events + "\n")
    with pytest.raises(UserError, match=message):
        scenarios.load(p)
    p.write_text(GOOD + events.replace("0.2", "0.3").replace("4.1", "4.3") + "\n")
    scenarios.load(p)  # a press apart is fine


@pytest.mark.parametrize("change, key", [
    (("initial_speed_mps = 11.1", "initial_speed_mps = -1.0"), "ego.initial_speed_mps"),
    (("lane = 0", "lane = 3"), "targets[0].lane"),
    (("speed_t_s = [0.0, 5.0]", "speed_t_s = [0.0, 0.0]"), "targets[0].speed_t_s"),
    (("speed_mps = [11.1, 0.0]", "speed_mps = [11.1, -2.0]"), "targets[0].speed_mps[1]"),
    (("speed_mps = [11.1, 0.0]", "speed_mps = [11.1]"), "targets[0].speed_t_s"),
    (("lane_change_to = 1", "lane_change_to = 7"), "targets[0].lane_change_to"),
    (('action = "cancel"', 'action = "jump"'), "driver_events[0].action"),
    (("time_gap_s = 1.5", "time_gap_s = 0.2"), "ego.time_gap_s"),
    (("duration_s = 10.0", 'duration_s = "long"'), "duration_s"),
    (("time_gap_s = 1.5", "time_gap_s = 1.5\ntime_gapp_s = 2.0"), "ego.time_gapp_s"),
    (('name = "t"', ""), "name"),
])
def test_bad_values_are_refused_with_key(tmp_path, change, key):
    p = tmp_path / "bad.toml"
    p.write_text(GOOD.replace(*change))
    with pytest.raises(UserError) as e:
        scenarios.load(p)
    msg = str(e.value)
    assert key in msg and str(p) in msg and "\n" not in msg


def test_malformed_toml_and_unknown_names(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("name = [unclosed\n")
    with pytest.raises(UserError, match="malformed TOML"):
        scenarios.load(p)
    with pytest.raises(UserError, match="unknown scenario 'no-such'"):
        scenarios.load("no-such")
    with pytest.raises(UserError, match="file not found"):
        scenarios.load(tmp_path / "missing.toml")
