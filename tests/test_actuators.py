"""The simulator's side of the ECU interface, on real frames: supervision, fallback, brake over throttle,
the driver's take-over; and its supervision clock through a stall."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from conftest import follow_scenario
from vehicle_sim import scenario as scenarios
from dbc.e2e import timeout_s
from vehicle_sim.node import SimNode
from vehicle_sim.scenario import TakeOverParams
from vehicle_sim.vehicle import VehicleParams

CLOSED = VehicleParams().throttle_v_closed
TIMEOUT_S = timeout_s(0.01, VehicleParams().actuators.supervision)  # of the 10 ms ACC_THROTTLE/ACC_BRAKE


def _drive(network, sim, until_s, throttle_v=4.0, brake_bar=0.0, stop_at_s=None, extra=None, tick=0.01):
    """An ECU stand-in: ACC_THROTTLE and ACC_BRAKE every tick until ``stop_at_s``; ``extra(t)`` adds frames."""
    tx = network.transmitter("ACC_ECU")
    k = 0
    while k * tick <= until_s + 1e-9:
        t = k * tick
        sim.advance(t)
        if stop_at_s is None or t < stop_at_s - 1e-9:
            sim.receive(tx.encode("ACC_THROTTLE", {"ThrottleActive": int(throttle_v > CLOSED),
                                                   "ThrottleVoltage": throttle_v}), t)
            sim.receive(tx.encode("ACC_BRAKE", {"BrakeActive": int(brake_bar > 0), "BrakePressure": brake_bar}), t)
            sim.receive(tx.encode("ACC_STATUS", {"Mode": 3}), t)
        for m in (extra(t) if extra else ()):
            sim.receive(m, t)
        k += 1


def _truth(sim):
    arrays, _ = sim.truth()
    return arrays


def test_the_ecu_falling_silent_closes_the_throttle_after_the_timeout(network):
    sim = SimNode(network, scenarios.load("cruise-60kph"), VehicleParams(), record_dt_s=0.001)
    _drive(network, sim, 1.0, throttle_v=4.0, stop_at_s=0.5)
    tr = _truth(sim)
    t, thr = tr["t_s"], tr["throttle_cmd_v"]
    assert np.all(thr[(t > 0.05) & (t <= 0.49 + TIMEOUT_S)] == pytest.approx(4.0))  # last frame at 0.49 s
    assert np.all(thr[t > 0.49 + TIMEOUT_S + 0.001] == CLOSED)
    assert [e.fallback for e in sim.actuators.events] == [True]


def test_a_lost_brake_request_is_ramped_out_not_dropped(network):
    sim = SimNode(network, scenarios.load("cruise-60kph"), VehicleParams(), record_dt_s=0.001)
    _drive(network, sim, 3.5, throttle_v=CLOSED, brake_bar=40.0, stop_at_s=1.0)
    tr = _truth(sim)
    t, brk = tr["t_s"], tr["brake_cmd_bar"]
    start = 0.99 + TIMEOUT_S
    ramp = VehicleParams().actuators.fallback_brake_ramp_bar_per_s
    after = (t > start + 0.002) & (t < start + 1.5)
    assert np.allclose(brk[after], np.maximum(0.0, 40.0 - ramp * (t[after] - start)), atol=ramp * 0.002)
    assert brk[t > start + 40.0 / ramp + 0.01].max() == 0.0


def test_brake_wins_over_throttle_and_comfort_braking_is_capped(network):
    sim = SimNode(network, scenarios.load("cruise-60kph"), VehicleParams(), record_dt_s=0.001)
    _drive(network, sim, 0.5, throttle_v=4.0, brake_bar=150.0)  # both asked at once, far beyond comfort
    tr = _truth(sim)
    late = tr["t_s"] > 0.05
    assert np.all(tr["throttle_cmd_v"][late] == CLOSED)
    assert tr["brake_cmd_bar"][late].max() == VehicleParams().actuators.comfort_brake_max_bar
    assert sim.actuators.clamped_frames > 40


def test_a_spoofed_brake_request_beside_the_live_ecu_is_detected_and_never_applied(network):
    """The issue's probe: ACC_BRAKE at 150 bar with a valid E2E (the data IDs are public) beside the ECU."""
    spoofer = network.transmitter("ACC_ECU")
    spoof = lambda t: [spoofer.encode("ACC_BRAKE", {"BrakeActive": 1, "EmergencyBrake": 1, "BrakePressure": 150.0})] \
        if 1.0 <= t < 2.0 else []
    alone = dataclasses.replace(scenarios.load("cruise-60kph"), takeover=TakeOverParams(takes_over=False))
    sim = SimNode(network, alone, VehicleParams(), record_dt_s=0.001)
    _drive(network, sim, 3.0, throttle_v=2.0, extra=spoof)
    tr = _truth(sim)
    assert tr["brake_cmd_bar"].max() == 0.0  # not one spoofed frame got through
    fallback = [e for e in sim.actuators.events if e.fallback]
    assert fallback and 1.0 <= fallback[0].t_s <= 1.0 + 0.05  # within a few cycles
    thr = tr["throttle_cmd_v"]
    assert np.all(thr[(tr["t_s"] > 1.06) & (tr["t_s"] < 2.0)] == CLOSED)  # fallback: idle
    assert thr[tr["t_s"] > 2.5].min() == pytest.approx(2.0)  # consistent again: the ECU is obeyed
    # (with nobody at the wheel: a driver would have taken over 1.2 s after the fallback)


def test_the_driver_takes_over_after_the_reaction_time_and_brakes_for_the_lead(network, tmp_path):
    sc = follow_scenario(tmp_path, duration=12.0, gap=30.0, lead_end=0.0)  # the lead brakes to a stop at 3-5 s
    sim = SimNode(network, sc, VehicleParams(), record_dt_s=0.001)
    _drive(network, sim, 12.0, throttle_v=CLOSED, stop_at_s=2.0)
    took = sim.takeover
    assert took.reason in ("actuator fallback", "ACC_STATUS timeout")  # the ECU fell silent: both went
    assert took.noticed_s == pytest.approx(2.0 - 0.01 + TIMEOUT_S, abs=0.011)
    tr, meta = sim.truth()
    braking = tr["t_s"][tr["brake_cmd_bar"] > 0]
    assert braking[0] >= took.from_s - 1e-9
    assert not meta["collision"] and meta["min_gap_m"] > 1.0
    assert tr["ego_speed_mps"][-1] < 2.0  # closing in slowly on the stopped lead, braking when near


def test_a_stalled_simulator_does_not_time_out_frames_that_could_not_arrive(network):
    """Real time after a host stall: 80 ms to integrate at once, but only one wake's worth of supervision time."""
    sim = SimNode(network, scenarios.load("cruise-60kph"), VehicleParams(), record_dt_s=0.001)
    tx = network.transmitter("ACC_ECU")
    sup = 0.0
    for k in range(50):
        t = k * 0.01
        sim.advance(t, sup)
        sim.receive(tx.encode("ACC_THROTTLE", {"ThrottleActive": 1, "ThrottleVoltage": 3.0}), sup)
        sim.receive(tx.encode("ACC_BRAKE", {}), sup)
        sup += 0.01
    sim.advance(0.49 + 0.08, sup + 0.012 - 0.01)  # the stall: 80 ms late, 12 ms credited
    tr = _truth(sim)
    assert tr["throttle_cmd_v"][-1] == pytest.approx(3.0) and not sim.actuators.events
