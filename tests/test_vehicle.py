"""The simulated car on its own: forces, lags and the no-reversing rule."""

from __future__ import annotations

import pytest

from vehicle_sim.vehicle import Command, Vehicle, VehicleParams, VehicleState, load_vehicle

DT = 0.001


def _drive(cmd: Command, v0: float, seconds: float, grade: float = 0.0) -> VehicleState:
    car = Vehicle(VehicleParams(), DT)
    s = VehicleState(v_mps=v0)
    for _ in range(int(seconds / DT)):
        s = car.step(s, cmd, grade)
    return s


def test_coast_down_matches_drag_rolling_resistance_and_engine_drag():
    p = VehicleParams()
    car = Vehicle(p, DT)
    coasting = VehicleState(v_mps=20.0, drive_force_n=-p.engine_brake_force_n)  # throttle long closed
    s = car.step(coasting, Command(p.throttle_v_closed, 0.0), 0.0)
    expected = -(0.5 * p.air_density_kgpm3 * p.cda_m2 * 400.0 + p.rolling_coeff * p.mass_kg * 9.80665
                 + p.engine_brake_force_n) / p.mass_kg
    assert s.a_mps2 == pytest.approx(expected, rel=1e-6)
    crawling = car.step(VehicleState(v_mps=1.0, drive_force_n=-p.engine_brake_force_n), Command(p.throttle_v_closed, 0.0), 0.0)
    # Engine drag fades out at crawling speed: the force command is a third of it at 1 m/s (fade 3 m/s).
    assert crawling.drive_force_n == pytest.approx(-p.engine_brake_force_n + (p.engine_brake_force_n * 2 / 3)
                                                   * DT / p.powertrain_lag_s, rel=1e-6)


def test_throttle_reaches_a_steady_speed_and_brakes_stop_without_reversing():
    p = VehicleParams()
    cruising = _drive(Command(p.throttle_v_closed + 1.0, 0.0), 20.0, 300.0)  # 25 % pedal
    # Steady state (power-limited there): 0.25 * P / v = drag + rolling + 0.75 * engine drag, solved for v.
    import numpy as np
    k = 0.5 * p.air_density_kgpm3 * p.cda_m2
    resist = p.rolling_coeff * p.mass_kg * 9.80665 + 0.75 * p.engine_brake_force_n
    roots = np.roots([k, 0.0, resist, -0.25 * p.drive_power_max_w])
    v_ss = max(r.real for r in roots if abs(r.imag) < 1e-9)
    assert cruising.v_mps == pytest.approx(v_ss, abs=0.1)
    stopped = _drive(Command(p.throttle_v_closed, 40.0), 10.0, 10.0)
    assert stopped.v_mps == 0.0 and stopped.a_mps2 == 0.0
    rolls_downhill = _drive(Command(p.throttle_v_closed, 0.0), 0.0, 2.0, grade=-0.1)
    assert rolls_downhill.v_mps > 1.0
    held_downhill = _drive(Command(p.throttle_v_closed, 40.0), 0.0, 5.0, grade=-0.1)
    assert held_downhill.v_mps == 0.0


def test_actuator_lags():
    p = VehicleParams()
    car = Vehicle(p, DT)
    s = VehicleState(v_mps=10.0)
    for _ in range(int(p.brake_lag_s / DT)):
        s = car.step(s, Command(p.throttle_v_closed, 50.0), 0.0)
    assert s.brake_bar == pytest.approx(50.0 * (1 - 0.3679), rel=0.01)  # one time constant


def test_vehicle_files(tmp_path):
    assert load_vehicle("midsize-sedan").mass_kg == 1500.0
    bad = tmp_path / "car.toml"
    bad.write_text("mass_kg = 50.0\n")
    from hilbase.errors import UserError
    with pytest.raises(UserError, match="mass_kg"):
        load_vehicle(bad)
