"""Lower controllers: fuzzy scheduler, filters, throttle and brake PIDs, switching, closed loop on vehicle_sim."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from acc_ecu.lower.accel import AccelerationController
from acc_ecu.lower.brake import BrakeController, BrakeState
from acc_ecu.lower.filters import DelayLag, LowPass1, LowPass2, limit
from acc_ecu.lower.fuzzy import DE_CENTRES, DE_SETS, E_CENTRES, E_SETS, RULES, FuzzyGainScheduler, infer
from acc_ecu.lower.throttle import ThrottleController, ThrottleState
from acc_ecu.params import EcuParams, ThrottleParams
from vehicle_sim.vehicle import Command, DeadTime, Vehicle, VehicleParams, VehicleState

TICK_S = 0.01
P = EcuParams()
unit = st.floats(-1.0, 1.0)
SETTINGS = settings(deadline=None, max_examples=200)  # no wall-clock limits in tests


def with_(params: EcuParams, table: str, **changes) -> EcuParams:
    return dataclasses.replace(params, **{table: dataclasses.replace(getattr(params, table), **changes)})


# --- fuzzy gain scheduler -------------------------------------------------------------------------

def reference_infer(x_e: float, x_de: float) -> np.ndarray:
    """All 35 rules, as the module docstring says: triangles, min for AND, weighted average of centres."""
    mu_e = np.maximum(0.0, 1.0 - np.abs(np.clip(x_e, -1, 1) - E_CENTRES) * (len(E_SETS) - 1) / 2)
    mu_de = np.maximum(0.0, 1.0 - np.abs(np.clip(x_de, -1, 1) - DE_CENTRES) * (len(DE_SETS) - 1) / 2)
    w = np.minimum.outer(mu_e, mu_de)
    return np.tensordot(w, RULES, 2) / w.sum()


def test_rule_tables_are_the_reports():
    # Table 1 row by row (e = NB..PB, de/dt = NB..PB), S/M/B as 0/0.5/1
    fp = [[1, 1, 1, 1, 1], [.5, 1, 1, 1, .5], [0, .5, 1, .5, 0], [0, 0, .5, 0, 0],
          [0, .5, 1, .5, 0], [.5, 1, 1, 1, .5], [1, 1, 1, 1, 1]]
    fi = [[0, 0, 0, 0, 0], [.5, 0, 0, 0, .5], [1, .5, 0, .5, 1], [1, 1, .5, 1, 1],
          [1, .5, 0, .5, 1], [.5, 0, 0, 0, .5], [0, 0, 0, 0, 0]]
    assert RULES.shape == (7, 5, 2)
    np.testing.assert_array_equal(RULES[:, :, 0], fp)
    np.testing.assert_array_equal(RULES[:, :, 1], fi)


@pytest.mark.parametrize("x_e, x_de, u_fp, u_fi", [
    (0.0, 0.0, 0.5, 0.5),        # ZO, ZO: M, M
    (1.0, 0.0, 1.0, 0.0),        # PB: B, S whatever de/dt
    (-1.0, 1.0, 1.0, 0.0),
    (-5.0, -3.0, 1.0, 0.0),      # beyond the universe: clipped to NB, NB
    (0.0, 1.0, 0.0, 1.0),        # ZO, PB: S, B
    (0.0, -0.5, 0.0, 1.0),       # ZO, NS
    (-1 / 3, 0.0, 1.0, 0.0),     # NS, ZO: B, S
    (2 / 3, 1.0, 0.5, 0.5),      # PM, PB: M, M
    (2 / 3, 0.5, 1.0, 0.0),      # PM, PS: B, S
])
def test_rule_peaks(x_e, x_de, u_fp, u_fi):
    assert infer(x_e, x_de) == pytest.approx((u_fp, u_fi))


@SETTINGS
@given(unit, unit)
def test_inference_matches_all_rules_reference(x_e, x_de):
    np.testing.assert_allclose(infer(x_e, x_de), reference_infer(x_e, x_de), atol=1e-12)


@SETTINGS
@given(unit, unit)
def test_inference_symmetric_in_e_and_de(x_e, x_de):
    u = infer(x_e, x_de)
    for other in (infer(-x_e, x_de), infer(x_e, -x_de), infer(-x_e, -x_de)):
        assert other == pytest.approx(u, abs=1e-12)
    assert all(0.0 <= v <= 1.0 for v in u)


@SETTINGS
@given(st.floats(-50, 50), st.floats(-500, 500), st.floats(0.01, 100), st.floats(0.001, 100),
       st.floats(0, 2), st.floats(0, 2))
def test_gains_stay_inside_zn_ranges(e, de, k_fe, k_fec, k_fp, k_fi):
    tp = dataclasses.replace(ThrottleParams(), k_fe=k_fe, k_fec=k_fec, k_fp=k_fp, k_fi=k_fi)
    f = FuzzyGainScheduler(tp)
    kp, ki = f.gains(e, de)
    ku, tu = tp.ku_pct_per_mps2, tp.tu_s
    assert tp.zn_kp_min * ku - 1e-9 <= kp <= tp.zn_kp_max * ku + 1e-9
    assert ku / (tp.zn_ti_max_tu * tu) - 1e-9 <= ki <= ku / (tp.zn_ti_min_tu * tu) + 1e-9


def test_gains_at_rest_are_mid_range_and_big_error_gives_big_kp_small_ki():
    f = FuzzyGainScheduler(P.throttle)
    assert f.gains(0.0, 0.0) == pytest.approx((0.5 * (f.kp_min + f.kp_max), 0.5 * (f.ki_min + f.ki_max)))
    assert f.gains(10.0, 0.0) == pytest.approx((f.kp_max, f.ki_min))
    assert f.gains(-10.0, 0.0) == pytest.approx((f.kp_max, f.ki_min))


# --- filters --------------------------------------------------------------------------------------

@pytest.mark.parametrize("tick_s", [0.005, 0.01, 0.02])
def test_second_order_lowpass_is_exact_at_the_samples(tick_s):
    wn = P.throttle.lpf_wn_rad_s
    f = LowPass2(wn, 1.0, tick_s)
    s, ys = f.initial_state(0.0), []
    for _ in range(int(2.0 / tick_s)):
        y, s = f.step(1.0, s)
        ys.append(y)
    t = tick_s * np.arange(1, len(ys) + 1)
    np.testing.assert_allclose(ys, 1.0 - (1.0 + wn * t) * np.exp(-wn * t), atol=1e-12)
    assert max(ys) <= 1.0 and np.all(np.diff(ys) >= 0.0)  # critically damped: no overshoot
    assert ys[-1] == pytest.approx(1.0, abs=1e-6)


def test_second_order_lowpass_at_rest_stays():
    f = LowPass2(10.0, 1.0, TICK_S)
    y, s = f.step(-0.7, f.initial_state(-0.7))
    assert y == pytest.approx(-0.7) and s.y_dot == pytest.approx(0.0, abs=1e-12)


def test_first_order_lowpass():
    assert LowPass1(0.0, TICK_S).step(3.0, 1.0) == 3.0  # tau 0: off
    f = LowPass1(0.05, TICK_S)
    assert f.step(2.0, None) == 2.0
    assert f.step(1.0, 0.0) == pytest.approx(TICK_S / (0.05 + TICK_S))


def test_delay_lag():
    f = DelayLag(0.03, 0.0, TICK_S)
    s, ys = f.initial_state(0.0), []
    for _ in range(5):
        y, s = f.step(1.0, s)
        ys.append(y)
    assert ys == [0.0, 0.0, 0.0, 1.0, 1.0]
    f = DelayLag(0.0, 0.05, TICK_S)
    assert f.step(1.0, f.initial_state(0.0))[0] == pytest.approx(TICK_S / (0.05 + TICK_S))


@SETTINGS
@given(st.floats(-500, 500), st.floats(0, 100), st.floats(0, 10), st.floats(1, 100))
def test_limit_keeps_rate_and_bounds(x, prev_frac, max_step, hi):
    prev = prev_frac / 100 * hi
    y = limit(x, prev, max_step, hi)
    assert 0.0 <= y <= hi and abs(y - prev) <= max_step + 1e-9


# --- throttle and brake ---------------------------------------------------------------------------

def test_throttle_error_is_taken_against_the_cars_expected_response():
    """While the model's dead time lasts, the car not answering yet is no error: nothing integrates."""
    tc = ThrottleController(P, TICK_S)
    s = ThrottleState()
    dead_ticks = round(P.vehicle_model.powertrain_delay_s / TICK_S)
    for _ in range(dead_ticks):
        pct, s = tc.step(1.0, 0.0, 15.0, -0.15, s)
        assert s.e_prev_mps2 == 0.0 and s.integral_pct == 0.0
    pct, s = tc.step(1.0, 0.0, 15.0, -0.15, s)
    assert s.e_prev_mps2 > 0.0


def test_throttle_anti_windup_leaves_saturation_at_once():
    tc = ThrottleController(P, TICK_S)
    s = ThrottleState()
    for _ in range(1000):  # 10 s asking 3 m/s^2 of a car that does not move: full throttle
        pct, s = tc.step(3.0, 0.0, 15.0, -0.15, s)
    assert pct == 100.0 and s.integral_pct == pytest.approx(0.0)
    pct, s = tc.step(3.0, 3.5, 15.0, -0.15, s)  # now too much: the throttle comes back at once
    assert pct < 100.0


def test_brake_anti_windup_leaves_saturation_at_once():
    bc = BrakeController(P, TICK_S)
    s = BrakeState()
    for _ in range(1000):  # 10 s asking -5 m/s^2 of a car that does not slow: full comfort pressure
        bar, s = bc.step(-5.0, 0.0, 15.0, -0.15, s)
    assert bar == P.brake.pressure_max_bar
    bar, s = bc.step(-5.0, -5.5, 15.0, -0.15, s)
    assert bar < P.brake.pressure_max_bar


@SETTINGS
@given(st.lists(st.floats(-0.3, 0.3), min_size=1, max_size=60))
def test_incremental_brake_pid_sums_to_positional_pid(errors):
    """Eq. 75's increments add up to eq. 69 (with e_0 = e_-1 = 0) while nothing clips."""
    p = with_(P, "brake", td_s=0.005, rate_bar_per_s=2000.0, pressure_max_bar=200.0)
    b = p.brake
    bc = BrakeController(p, TICK_S)
    a_des, coast = -5.0, -0.2
    ff = p.vehicle_model.mass_kg / p.vehicle_model.brake_force_per_bar_n * (coast - a_des)
    s, total, prev = BrakeState(pressure_bar=ff), 0.0, 0.0
    for e in errors:
        bar, s = bc.step(a_des, a_des + e, 15.0, coast, s)
        total += e
        positional = b.kp_bar_per_mps2 * (e + TICK_S / b.ti_s * total + b.td_s / TICK_S * (e - prev))
        assert bar == pytest.approx(ff + positional, abs=1e-9)
        prev = e


def test_brake_holds_still_at_standstill():
    bc = BrakeController(P, TICK_S)
    s = BrakeState()
    bars = []
    for _ in range(1000):
        bar, s = bc.step(-1.5, 0.0, 0.0, 0.0, s)
        bars.append(bar)
    assert bars[-1] == pytest.approx(bars[200]) and bars[-1] < P.brake.pressure_max_bar


# --- the acceleration controller ------------------------------------------------------------------

ctl = AccelerationController(P, TICK_S)
V_CLOSED = P.vehicle_model.throttle_v_closed
OPS = ("step", "step", "step", "emergency", "idle", "hold", "handover")
op_seq = st.lists(st.tuples(st.sampled_from(OPS), st.floats(-10, 4), st.floats(0, 50), st.floats(-10, 5)),
                  min_size=1, max_size=80)


def drive(seq):
    """Run an operation sequence; yield (op, actuation)."""
    s = ctl.initial_state()
    for op, a_des, v, a in seq:
        if op in ("step", "emergency"):
            act, s = ctl.step(a_des, v, a, s, emergency=op == "emergency")
        else:
            act, s = getattr(ctl, op)(s)
        yield op, act


@SETTINGS
@given(op_seq)
def test_throttle_and_brake_never_both_active(seq):
    for _, act in drive(seq):
        assert not (act.throttle_active and act.brake_active)
        assert act.throttle_active or act.throttle_v == V_CLOSED
        assert act.brake_active or act.brake_bar == 0.0
        assert V_CLOSED <= act.throttle_v <= P.vehicle_model.throttle_v_open
        assert 0.0 <= act.brake_bar <= P.safety.aeb_pressure_max_bar


@SETTINGS
@given(op_seq)
def test_rate_limits_hold(seq):
    thr_step = P.throttle.rate_pct_per_s * TICK_S / 100 * (P.vehicle_model.throttle_v_open - V_CLOSED)
    brk_step = P.brake.rate_bar_per_s * TICK_S
    prev = None
    for op, act in drive(seq):
        if op == "step" and act.throttle_active:
            last_v = prev.throttle_v if prev is not None and prev.throttle_active else V_CLOSED
            assert abs(act.throttle_v - last_v) <= thr_step + 1e-9
        if op == "step" and act.brake_active:  # comfort braking: from the last command, or released
            last = prev.brake_bar if prev is not None and prev.brake_active else 0.0
            assert act.brake_bar - last <= brk_step + 1e-9
            assert act.brake_bar >= min(last, P.brake.pressure_max_bar) - brk_step - 1e-9
            assert act.brake_bar <= P.brake.pressure_max_bar
        prev = act


@SETTINGS
@given(st.floats(0, 50), st.floats(-0.99, 0.99))
def test_neither_inside_the_buffer_zone(v, frac):
    h = P.switching.buffer_mps2
    a_des = ctl.coast_decel_mps2(v) + frac * h
    s = ctl.initial_state()
    for _ in range(5):
        act, s = ctl.step(a_des, v, a_des, s)
        assert not act.throttle_active and not act.brake_active
    above, _ = ctl.step(a_des + 2 * h, v, a_des + 2 * h, ctl.initial_state())
    below, _ = ctl.step(a_des - 2 * h, v, a_des - 2 * h, ctl.initial_state())
    assert above.throttle_active and below.brake_active


def test_coast_line():
    vm = P.vehicle_model
    v = 20.0
    expect = -(0.5 * vm.air_density_kgpm3 * vm.cda_m2 * v * v + vm.rolling_coeff * vm.mass_kg * 9.80665
               + vm.engine_brake_force_n) / vm.mass_kg
    assert ctl.coast_decel_mps2(v) == pytest.approx(expect)
    assert ctl.coast_decel_mps2(0.0) == 0.0


def test_engaging_starts_the_lowpass_at_the_measured_acceleration():
    act, s = ctl.step(2.0, 15.0, -0.3, ctl.initial_state())
    assert s.a_des_lpf.y == pytest.approx(-0.3, abs=0.02)
    assert not act.throttle_active  # the filtered demand is still on the coast line


def test_hold_and_idle():
    act, s = ctl.hold(ctl.initial_state())
    assert act.brake_active and act.brake_bar == P.modes.standstill_hold_bar
    assert not act.throttle_active and act.throttle_v == V_CLOSED
    act, s = ctl.idle(s)
    assert not act.brake_active and not act.throttle_active and act.brake_bar == 0.0
    assert s == ctl.initial_state()


def test_handover_ramps_the_brake_out_at_the_calibrated_rate():
    _, s = ctl.step(-8.0, 20.0, 0.0, ctl.initial_state(), emergency=True)
    start = s.brake.pressure_bar
    ramp = P.modes.fault_brake_ramp_bar_per_s * TICK_S
    bars = [start]
    while bars[-1] > 0.0:
        act, s = ctl.handover(s)
        assert act.throttle_v == V_CLOSED and not act.throttle_active
        assert act.brake_active == (act.brake_bar > 0.0)
        bars.append(act.brake_bar)
    steps = np.diff(bars)
    np.testing.assert_allclose(steps[:-1], -ramp, atol=1e-9)
    assert -ramp - 1e-9 <= steps[-1] < 0.0
    assert len(steps) == pytest.approx(start / ramp, abs=1)


def test_the_controller_not_in_use_is_reset():
    s, seen = ctl.initial_state(), set()
    for a_des in [2.0] * 100 + [-3.0] * 100 + [-0.1] * 100 + [2.0] * 100:  # throttle, brake, neither, throttle
        act, s = ctl.step(a_des, 15.0, 0.0, s)
        seen.add((act.throttle_active, act.brake_active))
        if not act.throttle_active:
            assert s.throttle == ThrottleState()
        if not act.brake_active:
            assert s.brake == BrakeState()
    assert seen == {(True, False), (False, True), (False, False)}


def test_emergency_brakes_at_once_then_hands_back_to_the_lowpass():
    _, s = ctl.step(-1.0, 20.0, -1.0, ctl.initial_state())
    act, s = ctl.step(-8.0, 20.0, 0.0, s, emergency=True)
    assert act.brake_active and act.brake_bar > P.brake.pressure_max_bar  # no rate limit, the AEB ceiling
    assert act.brake_bar <= P.safety.aeb_pressure_max_bar
    for _ in range(100):
        act, s = ctl.step(-8.0, 15.0, -7.5, s, emergency=True)
        assert s.a_des_lpf is None and act.brake_bar <= P.safety.aeb_pressure_max_bar
    act, s = ctl.step(-1.0, 15.0, -7.5, s)  # comfort again: the low-pass starts where the car is
    assert s.a_des_lpf.y == pytest.approx(-7.5, abs=0.05)
    assert act.brake_active and act.brake_bar == P.brake.pressure_max_bar


# --- closed loop on vehicle_sim -------------------------------------------------------------------

def closed_loop(a_des: float, v0: float, seconds: float, seed: int = 0):
    """The controller at 10 ms on the 1 ms plant with its powertrain dead time, as vehicle_sim's node runs
    it; speed and acceleration with sensor noise, one tick late."""
    vp = VehicleParams()
    car, dead = Vehicle(vp, 0.001), DeadTime(vp.powertrain_delay_s, 0.001, vp.throttle_v_closed)
    s, cs = VehicleState(v_mps=v0), ctl.initial_state()
    rng = np.random.default_rng(seed)
    meas = (s.v_mps, s.a_mps2)
    log = []
    for k in range(round(seconds / TICK_S)):
        act, cs = ctl.step(a_des, meas[0], meas[1], cs)
        meas = (s.v_mps + rng.normal(0.0, 0.02), s.a_mps2 + rng.normal(0.0, 0.05))
        for _ in range(10):
            s = car.step(s, Command(dead.push(act.throttle_v), act.brake_bar), 0.0)
        log.append(((k + 1) * TICK_S, s.a_mps2, act))
    return log


@pytest.mark.parametrize("a_des, throttle", [(1.0, True), (-2.0, False)])
def test_closed_loop_step_is_tracked(a_des, throttle):
    log = closed_loop(a_des, 15.0, 4.0)
    late = [(a, act) for t, a, act in log if t >= 1.5]
    assert max(abs(a - a_des) for a, _ in late) < 0.1
    assert all(act.throttle_active == throttle and act.brake_active != throttle for _, act in late)
    assert max(a * np.sign(a_des) for _, a, _ in log) < abs(a_des) * 1.15  # no big overshoot
