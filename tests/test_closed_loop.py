"""Closed-loop SIL: the ECU and the simulator through the real codec, judged on ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import FOLLOW_TOML, sil_summary
from test_scenarios import TABLE3_AND_FIG20
from vehicle_sim import scenario as scenarios


def _scenario(tmp_path, **kw):
    p = tmp_path / "s.toml"
    p.write_text(FOLLOW_TOML.format(**{"duration": 40.0, "gap": 40.0, "lead_end": 15.0, "noise": "false", **kw}))
    return scenarios.load(p)


def test_steady_following_settles_to_the_desired_gap(network, tmp_path):
    # Start 12.5 m farther back than desired (d_des = 1.5 * 15 + 5 = 27.5 m); the lead holds 15 m/s.
    s, data = sil_summary(network, _scenario(tmp_path, gap=40.0))
    t, gap, v = data.truth["t_s"], data.truth["gap_m"], data.truth["ego_speed_mps"]
    late = t > 30.0
    d_des = 1.5 * v[late] + 5.0
    assert np.max(np.abs(gap[late] - d_des)) < 0.3
    assert np.max(np.abs(v[late] - 15.0)) < 0.05
    assert not s["collision"] and s["actuator_overlap_ticks"] == 0


def test_following_recovers_after_a_lead_speed_step(network, tmp_path):
    # Lead steps down 15 -> 10 m/s within 2 s; the distance error stays bounded and settles again.
    s, data = sil_summary(network, _scenario(tmp_path, gap=27.5, lead_end=10.0, noise="true"))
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
