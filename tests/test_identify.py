"""`acc-hil identify`: relay feedback on the throttle loop, in SIL through the real SimNode and DBC codec.

The simulated car has a powertrain dead time (``VehicleParams.powertrain_delay_s``, 0.1 s: manifold
filling, combustion, driveline) and engine braking at closed throttle, blended out as the pedal
opens. The dead time is what puts the loop's -180 degree point near 0.5 s, where the relay's swing
is well clear of the noise; the result is checked against the sampled loop's frequency response,
computed independently below. Engine braking enters that loop's gain: f = frac F_max - (1 - frac)
F_eng, so a percent of throttle is (F_max + F_eng) / 100 of force, 12 % more than F_max alone at
50 km/h (22 % at 100 km/h, where the power limit cuts F_max), and it raises the throttle that
holds a speed. The same car with ``powertrain_delay_s = 0`` reaches -180 degrees only through the
ECU's sampling and acceleration filter, at six ticks' period, where the 0.25 s powertrain lag cuts
the relay's swing to a few LongAccel steps and a fraction of the filtered sensor noise: no relay
within the throttle's authority lifts it out, so the experiment must refuse, and does.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib

import numpy as np
import pytest

from acc_ecu.params import G_MPS2, EcuParams, ThrottleParams, load_params
from calibration.identify import (NOISE_MARGIN, RESOLUTION_STEPS, Relay, identify, report, throttle_values,
                                  toml_table, write_table)
from conftest import acc_hil
from hilbase.errors import UserError
from vehicle_sim.vehicle import VehicleParams, load_vehicle

TICK_S = 0.01
# The frame carries the acceleration of the step before it, and a command acts from the step after
# the tick: 2 ms of the simulator's 1 ms grid on top of the tick's hold and the powertrain's dead time.
SUB_TICK_DELAY_S = 0.002
NO_DEAD_TIME = dataclasses.replace(VehicleParams(), name="no-dead-time", powertrain_delay_s=0.0)
NO_ENGINE_BRAKE = dataclasses.replace(VehicleParams(), name="no-engine-brake", engine_brake_force_n=0.0)


def run(network, vehicle: VehicleParams | None = None, speed_kph=50.0, relay_pct=None, noise=False,
        duration_s=20.0):
    return identify(vehicle or VehicleParams(), EcuParams(), speed_kph, relay_pct, TICK_S,
                    duration_s, noise, network)


def force_per_pct(p: VehicleParams, speed_mps: float, engine_brake: bool = True) -> float:
    """d(drive force)/d(throttle %) of the simulated car, in N: (F_max + F_eng) / 100 above the fade speed."""
    f_max = min(p.drive_force_max_n, p.drive_power_max_w / max(speed_mps, 1.0))
    f_eng = p.engine_brake_force_n * min(1.0, speed_mps / p.engine_brake_fade_mps) if engine_brake else 0.0
    return (f_max + f_eng) / 100.0


def holding_throttle_pct(p: VehicleParams, speed_mps: float) -> float:
    """The simulated car's throttle for steady speed on a flat road: frac F_max - (1 - frac) F_eng = resistance."""
    resist = 0.5 * p.air_density_kgpm3 * p.cda_m2 * speed_mps ** 2 + p.rolling_coeff * p.mass_kg * G_MPS2
    f_eng = p.engine_brake_force_n * min(1.0, speed_mps / p.engine_brake_fade_mps)
    return (resist + f_eng) / force_per_pct(p, speed_mps)


def sampled_loop_ultimate(gain_per_pct: float, lag_s: float, filter_s: float, delay_s: float,
                          tick_s: float = TICK_S) -> tuple[float, float]:
    """(K_u, T_u) of the linear loop: throttle held per tick -> gain / (lag s + 1) delayed -> sample -> filter."""
    w = np.linspace(0.5, math.pi / tick_s * 0.999, 400_000)
    z = np.exp(1j * w * tick_s)
    whole, frac = divmod(delay_s, tick_s)
    p, q = math.exp(-tick_s / lag_s), math.exp(-(tick_s - frac) / lag_s)
    plant = gain_per_pct * ((1 - q) * z + (q - p)) / (z * (z - p)) * z ** -whole  # modified z-transform, ZOH
    alpha = tick_s / (filter_s + tick_s)
    loop = plant * alpha / (1 - (1 - alpha) / z)
    i = int(np.argmax(np.unwrap(np.angle(loop)) < -math.pi))
    return 1.0 / abs(loop[i]), 2 * math.pi / w[i]


def linear_ultimate(p: VehicleParams, speed_kph: float, engine_brake: bool = True) -> tuple[float, float]:
    """The sampled loop's (K_u, T_u) for the simulated car at this speed, in %/(m/s^2) and s."""
    gain = force_per_pct(p, speed_kph / 3.6, engine_brake) / p.mass_kg
    return sampled_loop_ultimate(gain, p.powertrain_lag_s, EcuParams().throttle.accel_filter_s,
                                 p.powertrain_delay_s + SUB_TICK_DELAY_S)


@pytest.fixture(scope="module")
def default_car(network):
    return run(network)


def test_relay_switches_on_the_sign_of_the_error():
    r = Relay(4.0, 3.0)
    assert r.step(0.2, False) == (7.0, True)
    assert r.step(-0.01, True) == (1.0, False)
    assert r.step(0.0, True) == (7.0, True) and r.step(0.0, False) == (1.0, False)


def test_the_car_without_dead_time_is_refused_not_misread(network):
    # Physics first: without the dead time the sampled loop's -180 degrees is at a few ticks' period, where
    # a relay d swings 4 d / (pi K_u): the default 10 % within RESOLUTION_STEPS of LongAccel's step, and even
    # d = u0, the most that does not clip, far inside NOISE_MARGIN of the filtered noise (> 0.01 rms, below).
    ku, tu = linear_ultimate(NO_DEAD_TIME, 50.0)
    assert tu < 8 * TICK_S
    resolution = network.message("VEHICLE_STATE").get_signal_by_name("LongAccel").scale
    assert 4 * 10.0 / (math.pi * ku) < RESOLUTION_STEPS * resolution
    assert 4 * holding_throttle_pct(NO_DEAD_TIME, 50 / 3.6) / (math.pi * ku) < 0.5 * NOISE_MARGIN * 0.01
    with pytest.raises(UserError, match="does not stand out of the filtered acceleration's noise"):
        identify(NO_DEAD_TIME, network=network)
    with pytest.raises(UserError, match="resolution"):
        identify(NO_DEAD_TIME, noise=False, network=network)


def test_dead_time_car_gives_the_sampled_loops_ultimate_point(default_car):
    p, f = VehicleParams(), EcuParams().throttle.accel_filter_s
    r = default_car
    assert p.powertrain_delay_s == 0.1 and r.vehicle == "midsize-sedan"
    assert r.cycles >= 20 and r.period_cv < 0.05 and abs(r.phase_deg + 180.0) < 10.0
    # Every lag adds at most omega * T of phase, so -180 degrees needs omega_u >= pi / (sum of all delays
    # and lags): T_u <= 2 * that sum. A sampled relay cannot switch faster than every tick: T_u >= 2 ticks.
    assert 2 * TICK_S < r.tu_s < 2 * (p.powertrain_delay_s + p.powertrain_lag_s + f + TICK_S)
    # Lags and delays only attenuate: |G(j omega_u)| < G(0) = (F_max + F_eng) / (100 m) per %, so K_u > 1 / G(0).
    assert r.ku_pct_per_mps2 > p.mass_kg / force_per_pct(p, 50 / 3.6)
    ku, tu = linear_ultimate(p, 50.0)
    # Engine drag is 10 % of this loop's gain (700 of 6700 N per 100 %): 3 % tells it apart. T_u: the relay
    # switches on ticks, so its half period is a whole number of them and its period within a tick (2 %).
    assert r.ku_pct_per_mps2 == pytest.approx(ku, rel=0.03)
    assert r.tu_s == pytest.approx(tu, rel=0.02)
    ku_without_engine_drag, _ = linear_ultimate(p, 50.0, engine_brake=False)
    assert r.ku_pct_per_mps2 < 0.93 * ku_without_engine_drag


def test_engine_braking_raises_the_loop_gain_and_the_holding_throttle(network, default_car):
    coasting = run(network, NO_ENGINE_BRAKE)
    # Same powertrain dynamics, so the same -180 degree point; only the force per % differs, by
    # (F_max + F_eng) / F_max, and K_u by its inverse.
    assert coasting.tu_s == pytest.approx(default_car.tu_s, rel=0.02)
    ratio = force_per_pct(VehicleParams(), 50 / 3.6) / force_per_pct(VehicleParams(), 50 / 3.6, engine_brake=False)
    assert coasting.ku_pct_per_mps2 / default_car.ku_pct_per_mps2 == pytest.approx(ratio, rel=0.01)
    # The settle phase finds the throttle the car needs, not the ECU model's: 14 % with the engine's
    # 700 N to overcome, 4 % without it.
    for car, r in ((VehicleParams(), default_car), (NO_ENGINE_BRAKE, coasting)):
        assert r.u0_pct == pytest.approx(holding_throttle_pct(car, 50 / 3.6), abs=0.15)
    assert default_car.relay_pct == 10.0  # the cap: 90 % of u0 is more
    assert coasting.relay_pct == pytest.approx(0.9 * coasting.u0_pct)


def test_sensor_noise_does_not_move_the_result(network, default_car):
    noisy = run(network, noise=True, duration_s=30.0)
    assert noisy.noise_rms_mps2 > 0.01 and default_car.noise_rms_mps2 < 0.005
    assert noisy.amplitude_mps2 > 2 * NOISE_MARGIN * noisy.noise_rms_mps2
    assert noisy.ku_pct_per_mps2 == pytest.approx(default_car.ku_pct_per_mps2, rel=0.1)
    assert noisy.tu_s == pytest.approx(default_car.tu_s, rel=0.05)


def test_slower_powertrain_oscillates_slower_with_a_higher_ultimate_gain(network, tmp_path, default_car):
    path = tmp_path / "slow.toml"
    p = VehicleParams()
    path.write_text(f'name = "slow-powertrain"\npowertrain_lag_s = {2 * p.powertrain_lag_s}\n'
                    f'powertrain_delay_s = {p.powertrain_delay_s}\n')
    slow = run(network, load_vehicle(path))
    assert slow.vehicle == "slow-powertrain"
    # The lag adds phase, so -180 degrees comes at a lower frequency.
    assert slow.tu_s > 1.03 * default_car.tu_s
    # Above the lag's corner (omega_u ~ 12 rad/s >> 1 / 0.25 s) |1 / (j omega T + 1)| ~ 1 / (omega T): twice
    # T, twice K_u at the same frequency; the lower omega_u takes a little of that back.
    assert 1.4 < slow.ku_pct_per_mps2 / default_car.ku_pct_per_mps2 < 2.0


def test_relay_amplitude_does_not_change_the_ultimate_gain(network):
    # Describing-function check, at 100 km/h where the power limit cuts F_max to 3.2 kN (engine drag is
    # then 18 % of the loop gain) and the 30 % throttle holding the speed leaves room for either relay.
    small, large = (run(network, speed_kph=100.0, relay_pct=d) for d in (3.0, 8.0))
    assert large.amplitude_mps2 > 2 * small.amplitude_mps2
    assert small.ku_pct_per_mps2 == pytest.approx(large.ku_pct_per_mps2, rel=0.1)
    assert small.tu_s == pytest.approx(large.tu_s, rel=0.05)
    ku, tu = linear_ultimate(VehicleParams(), 100.0)
    assert large.ku_pct_per_mps2 == pytest.approx(ku, rel=0.03)
    assert large.tu_s == pytest.approx(tu, rel=0.02)


def test_relay_that_would_clip_at_closed_throttle_is_refused(network):
    # Engine braking keeps the holding throttle at (resistance + F_eng) / (F_max + F_eng), 14 % at
    # 50 km/h: the default relay (10 %) fits, one past u0 does not; a car without engine drag
    # holds 50 km/h with 4 %, so 8 % clips there.
    with pytest.raises(UserError, match="would clip at 0 %"):
        identify(VehicleParams(), relay_pct=20.0, noise=False, network=network)
    with pytest.raises(UserError, match="would clip at 0 %"):
        identify(NO_ENGINE_BRAKE, relay_pct=8.0, noise=False, network=network)


@pytest.mark.parametrize("kwargs, needle", [
    ({"speed_kph": 5.0}, "speed"), ({"relay_pct": 0.0}, "relay amplitude"), ({"relay_pct": 60.0}, "relay amplitude"),
    ({"tick_s": 0.005}, "tick"), ({"duration_s": 5.0}, "duration"),
])
def test_bad_inputs_are_refused_before_running(network, kwargs, needle):
    with pytest.raises(UserError, match=needle):
        identify(VehicleParams(), network=network, **kwargs)


def test_report_and_written_table_load_back(tmp_path, default_car):
    r = default_car
    throttle = EcuParams().throttle
    text = report(r, throttle)
    (kp_lo, kp_hi), (ki_lo, ki_hi) = r.zn_ranges(throttle)
    ku, tu = r.ku_pct_per_mps2, r.tu_s
    assert (kp_lo, kp_hi) == pytest.approx((throttle.zn_kp_min * ku, throttle.zn_kp_max * ku))
    assert (ki_lo, ki_hi) == pytest.approx((ku / (throttle.zn_ti_max_tu * tu), ku / (throttle.zn_ti_min_tu * tu)))
    report_factors = dataclasses.replace(throttle, zn_kp_min=0.3, zn_kp_max=0.7, zn_ti_max_tu=1.0, zn_ti_min_tu=0.25)
    (kp_lo, kp_hi), (ki_lo, ki_hi) = r.zn_ranges(report_factors)  # eqs. 67-68 with the report's factors
    assert (kp_lo, kp_hi, ki_lo, ki_hi) == pytest.approx((0.3 * ku, 0.7 * ku, ku / tu, ku / (0.25 * tu)))
    (kp_lo, kp_hi), (ki_lo, ki_hi) = r.zn_ranges(throttle)
    assert f"K_u = {r.ku_pct_per_mps2:.4g} %/(m/s^2)" in text and f"T_u = {r.tu_s:.3g} s" in text
    assert f"[{kp_lo:.4g}, {kp_hi:.4g}] %/(m/s^2)" in text and f"[{ki_lo:.4g}, {ki_hi:.4g}] %/(m/s^2)/s" in text
    table = text[text.index("# acc-hil identify"):]
    assert tomllib.loads(table) == {"throttle": throttle_values(r)} and "note:" not in text
    out = tmp_path / "cal.toml"
    write_table(out, r)
    p = load_params(str(out))
    assert (p.throttle.ku_pct_per_mps2, p.throttle.tu_s) == tuple(throttle_values(r).values())
    assert p.throttle.ku_pct_per_mps2 == pytest.approx(r.ku_pct_per_mps2, rel=1e-3)


def test_write_into_an_existing_calibration_needs_force_and_keeps_the_rest(tmp_path, default_car):
    path = tmp_path / "cal.toml"
    original = '# bench car\ncontroller = "pid"\n\n[throttle]\n# tuned by hand\nk_fe = 0.9\ntu_s = 0.3\n\n[brake]\nti_s = 0.5\n'
    path.write_text(original)
    with pytest.raises(UserError, match="exists; add --force"):
        write_table(path, default_car)
    assert path.read_text() == original
    write_table(path, default_car, force=True)
    text = path.read_text()
    assert "# bench car" in text and "# tuned by hand" in text
    p = load_params(str(path))
    assert (p.controller, p.throttle.k_fe, p.brake.ti_s) == ("pid", 0.9, 0.5)
    assert (p.throttle.ku_pct_per_mps2, p.throttle.tu_s) == tuple(throttle_values(default_car).values())
    bare = tmp_path / "bare.toml"
    bare.write_text("[brake]\nti_s = 0.5\n")
    write_table(bare, default_car, force=True)
    assert load_params(str(bare)).throttle.tu_s == throttle_values(default_car)["tu_s"]


def test_a_table_the_calibration_would_refuse_is_not_written(tmp_path, default_car):
    ku_max = {f.name: f for f in dataclasses.fields(ThrottleParams)}["ku_pct_per_mps2"].metadata["hi"]
    huge = dataclasses.replace(default_car, ku_pct_per_mps2=2.0 * ku_max)
    assert "note: acc_ecu.params refuses" in report(huge, EcuParams().throttle)
    out = tmp_path / "cal.toml"
    with pytest.raises(UserError, match="not written.*ku_pct_per_mps2"):
        write_table(out, huge)
    assert list(tmp_path.iterdir()) == []
    dotted = tmp_path / "dotted.toml"
    dotted.write_text("throttle.tu_s = 0.3\n")
    with pytest.raises(UserError, match="plain \\[throttle\\] table"):
        write_table(dotted, default_car, force=True)
    assert dotted.read_text() == "throttle.tu_s = 0.3\n"
    assert "[throttle]" in toml_table(default_car)


def _one_error_line(r, *needles):
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), r.stderr
    for n in needles:
        assert n in lines[0], lines[0]


@pytest.mark.parametrize("args, needles", [
    (["--relay-pct", "0"], ["--relay-pct"]),
    (["--tick-ms", "5"], ["--tick-ms"]),
    (["--speed-kph", "300"], ["--speed-kph"]),
    (["--vehicle", "no-such-car"], ["unknown vehicle 'no-such-car'"]),
    (["--force"], ["--force goes with --write"]),
])
def test_cli_bad_inputs(args, needles):
    _one_error_line(acc_hil("identify", *args), *needles)


def test_cli_refuses_to_overwrite_before_running_and_reports_the_plant(tmp_path):
    existing = tmp_path / "cal.toml"
    existing.write_text("[brake]\nti_s = 0.5\n")
    _one_error_line(acc_hil("identify", "--write", str(existing)), "exists; add --force")
    assert existing.read_text() == "[brake]\nti_s = 0.5\n"
    # The default car, as shipped (0.1 s dead time, engine braking), sensor noise on: identified and written.
    out = tmp_path / "new.toml"
    r = acc_hil("identify", "--duration-s", "15", "--write", str(out))
    assert r.returncode == 0, r.stderr
    assert "throttle loop of midsize-sedan at 50 km/h" in r.stdout and "sensor noise on" in r.stdout
    assert r.stdout.rstrip().endswith(f"wrote {out}") and "note:" not in r.stdout
    p = load_params(str(out))
    shown = re.search(r"K_u = (\S+) %/\(m/s\^2\)\s+T_u = (\S+) s", r.stdout)
    assert p.throttle.ku_pct_per_mps2 == pytest.approx(float(shown[1]), rel=1e-3)
    assert p.throttle.tu_s == pytest.approx(float(shown[2]), rel=1e-2)
    ku, tu = linear_ultimate(VehicleParams(), 50.0)
    assert p.throttle.ku_pct_per_mps2 == pytest.approx(ku, rel=0.1)  # the noise's allowance, as above
    assert p.throttle.tu_s == pytest.approx(tu, rel=0.05)
    assert sorted(f.name for f in tmp_path.iterdir()) == ["cal.toml", "new.toml"]  # no temporary left
