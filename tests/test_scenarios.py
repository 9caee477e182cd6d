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


@pytest.mark.parametrize("change, message", [
    (("lane_change_to = 1", ""), "'targets[0].lane_change_at_s' and 'targets[0].lane_change_to' go together"),
    (("lane_change_at_s = 2.0", "lane_change_at_s = 12.0"),
     "'targets[0].lane_change_at_s' = 12.0 exceeds 'duration_s' = 10.0"),
    (("lane = 0", "lane = 0\nspeed_sine_amplitude_mps = 1.0"),
     "'targets[0].speed_sine_amplitude_mps' = 1.0 would make the speed negative"),
    (("lane = 0", "lane = 0\nsine_amplitude_mps = 1.0"), "unknown key 'targets[0].sine_amplitude_mps'"),
    (("speed_t_s = [0.0, 5.0]", "speed_t_s = [0.0, 5.0, 6.0]"),
     "'targets[0].speed_t_s' and 'targets[0].speed_mps' must have the same length"),
    (("at_s = 4.0", "at_s = 11.0"), "'driver_events[0].at_s' = 11.0 exceeds 'duration_s' = 10.0"),
    (('action = "cancel"', 'action = "cancel"\nvalue = 1.0'),
     "'driver_events[0].value' does not apply to 'cancel'; remove it"),
    (('action = "cancel"', 'action = "cancel"\nduration_s = 1.0'),
     "'driver_events[0].duration_s' does not apply to 'cancel', only pedals are held; remove it"),
    (("value = 12.0", ""), "missing key 'driver_events[1].value' ('set_speed' takes a number)"),
    (("value = 12.0", "value = 80.0"), "'driver_events[1].value' = 80.0 is out of range [0.0, 70.0] for 'set_speed'"),
    (("value = 12.0", "value = true"), "'driver_events[1].value' must be a number for 'set_speed', got True"),
    (('action = "set_speed"', 'action = "main_switch"'),
     "'driver_events[1].value' must be true or false for 'main_switch', got 12.0"),
    (('action = "set_speed"', 'action = "time_gap"'),
     "'driver_events[1].value' = 12.0 is out of range [0.8, 3.0] for 'time_gap'"),
    (('action = "cancel"', 'action = "brake_pedal"\nduration_s = 20.0'),
     "'driver_events[0].duration_s' = 20.0 exceeds 'duration_s' = 10.0"),
    (("[ego]", "[road]\ngrade_t_s = [0.0, 5.0]\ngrade = [0.0]\n[ego]"),
     "'road.grade_t_s' and 'road.grade' must have the same length"),
    (("[ego]", "[road]\ngrade_t_s = [0.0, 5.0]\ngrade = [0.0, 0.5]\n[ego]"),
     "'road.grade[1]' = 0.5 is out of range [-0.3, 0.3] -"),
    (("[ego]", "[sensors]\nseed = 1.5\n[ego]"), "'sensors.seed' must be an integer, got 1.5"),
    (("[ego]", "[driver]\nreaction_s = 0.0\n[ego]"), "'driver.reaction_s' = 0.0 is out of range [0.2, 5.0] s"),
    (("[ego]", '[[faults]]\nkind = "lost"\nat_s = 2.0\n[ego]'),
     "missing key 'faults[0].frame' (fault 'lost' acts on one frame)"),
    (("[ego]", '[[faults]]\nkind = "babble"\nframe = "RADAR_OBJ_1"\nat_s = 2.0\n[ego]'),
     "'faults[0].frame' = 'RADAR_OBJ_1' does not apply to fault 'babble', which acts on the bus; remove it"),
    (("[ego]", '[[faults]]\nkind = "babble"\n[ego]'), "missing key 'faults[0].at_s'"),
    (("[ego]", '[[faults]]\nkind = "babble"\nat_s = 12.0\n[ego]'),
     "'faults[0].at_s' = 12.0 exceeds 'duration_s' = 10.0"),
    (("[ego]", '[[faults]]\nkind = "jam"\nat_s = 2.0\n[ego]'), "'faults[0].kind' = 'jam' is unknown; use one of: "
     "drop-one, drop-burst, lost, delay, bad-crc, frozen, frozen-data, out-of-range, second-sender, babble, "
     "ecu-silent, sensors-silent"),
])
def test_cross_key_rules_are_refused_with_their_keys(tmp_path, change, message):
    assert change[0] in GOOD
    p = tmp_path / "bad.toml"
    p.write_text(GOOD.replace(*change, 1))
    with pytest.raises(UserError) as e:
        scenarios.load(p)
    assert str(e.value).startswith(f"{p}: {message}")


def test_each_action_takes_its_keys(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(GOOD.replace('action = "cancel"', 'action = "main_switch"\nvalue = false')
                 + '[[driver_events]]\nat_s = 6.0\naction = "brake_pedal"\n'
                 + '[[driver_events]]\nat_s = 7.0\naction = "accel_pedal"\nvalue = 30\nduration_s = 2.0\n'
                 + '[[faults]]\nkind = "drop-burst"\nframe = "RADAR_OBJ_1"\nat_s = 3.0\nframes = 3\n')
    sc = scenarios.load(p)
    assert [(e.action, e.value, e.duration_s) for e in sc.driver_events] == [
        ("set_speed", 12.0, None), ("main_switch", False, None), ("brake_pedal", None, 1.0),  # a pedal held 1 s
        ("accel_pedal", 30.0, 2.0)]
    assert sc.faults == (scenarios.FaultSpec(kind="drop-burst", frame="RADAR_OBJ_1", at_s=3.0, frames=3),)


def test_malformed_toml_and_unknown_names(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("name = [unclosed\n")
    with pytest.raises(UserError, match="malformed TOML"):
        scenarios.load(p)
    with pytest.raises(UserError, match="unknown scenario 'no-such'"):
        scenarios.load("no-such")
    with pytest.raises(UserError, match="file not found"):
        scenarios.load(tmp_path / "missing.toml")
