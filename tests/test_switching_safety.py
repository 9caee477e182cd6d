"""CCS/ACC switching, the safety layer (FCW/AEB), stop & go and the fault handover, as pure steps."""

from __future__ import annotations

import dataclasses
import math

from hypothesis import given, settings
from hypothesis import strategies as st

from acc_ecu.params import EcuParams, SafetyParams, SwitchingParams
from acc_ecu.safety import SafetyState, step_safety, ttc_s
from acc_ecu.signals import DriverInputs, EcuInputs, FaultReason, FaultSource, Mode, RadarObject
from acc_ecu.stack import AccStack
from acc_ecu.switching import Situation, SwitchState, step_switch

SW = SwitchingParams()
D_DES = 30.0
TICK = 0.01


def _sit(gap, rel=0.0, a_follow=0.0, a_cruise=0.0, a_prev=0.0, stopped=False):
    return Situation(gap, D_DES, rel, a_follow, a_cruise, a_prev, stopped)


def test_distance_criterion_has_the_t_safety_band_as_hysteresis():
    speed = SwitchState(False)
    # Approaching at the desired gap's edge: speed control keeps the car until the gap is below d_desire.
    assert not step_switch(_sit(D_DES + 0.1), SW, speed).distance_control
    inside = step_switch(_sit(D_DES - 0.1), SW, speed)
    assert inside.distance_control
    # Distance control keeps it while the gap overshoots up to L_desire = 1.12 d_desire ...
    for gap in (D_DES, D_DES * 1.05, D_DES * SW.t_safety - 0.01):
        assert step_switch(_sit(gap), SW, inside).distance_control
    # ... and hands back beyond it, when distance control does not ask for less than speed control.
    assert not step_switch(_sit(D_DES * SW.t_safety + 0.1), SW, inside).distance_control
    assert step_switch(_sit(D_DES * SW.t_safety + 0.1, a_follow=-0.5), SW, inside).distance_control


def test_approach_criterion_starts_distance_control_early_when_closing_in():
    far = _sit(3 * D_DES, rel=-8.0, a_follow=-0.6, a_cruise=0.0)
    assert step_switch(far, SW, SwitchState(False)).distance_control
    assert not step_switch(dataclasses.replace(far, a_follow_mps2=-0.05), SW, SwitchState(False)).distance_control
    # Far away, both ramping up from the same present demand (mpc's own jerk limit) is not asking for less ...
    ramp = _sit(3 * D_DES, rel=-6.0, a_follow=0.025, a_cruise=2.0, a_prev=0.0)
    assert not step_switch(ramp, SW, SwitchState(False)).distance_control
    # ... nor beyond L_desire; within it, a lead accelerating more gently than speed control would is.
    assert step_switch(dataclasses.replace(ramp, gap_m=0.99 * D_DES * SW.t_safety), SW,
                       SwitchState(False)).distance_control


def test_velocity_criterion_hands_back_once_while_the_lead_pulls_away():
    following = SwitchState(True)
    pulls_away = _sit(D_DES * 0.8, rel=SW.lead_faster_mps + 0.5, a_follow=-0.4, a_cruise=1.0)
    s = step_switch(pulls_away, SW, following)
    assert not s.distance_control  # the lead is faster: speed control is safe even inside L_desire
    assert step_switch(dataclasses.replace(pulls_away, stopped=True), SW, following).distance_control  # at a stop
    assert not step_switch(pulls_away, SW, s).distance_control  # and speed control keeps it meanwhile
    # A lead only a little faster now keeps it (hysteresis) ...
    s = step_switch(_sit(D_DES * 0.8, rel=0.2, a_follow=-0.4, a_cruise=1.0), SW, s)
    assert not s.distance_control
    # ... ego caught up: distance control again, and the velocity criterion is spent for this encounter ...
    s = step_switch(_sit(D_DES * 0.8, rel=-0.1, a_follow=-0.4, a_cruise=1.0), SW, s)
    assert s.distance_control and not s.velocity_armed
    assert step_switch(pulls_away, SW, s).distance_control
    # ... until the gap has recovered to d_desire.
    s = step_switch(_sit(D_DES, rel=0.0), SW, s)
    assert s.velocity_armed and not step_switch(pulls_away, SW, s).distance_control


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0.9, 1.1), st.floats(-0.5, 0.5), st.floats(-0.3, 0.3)), min_size=50,
                max_size=300))
def test_steady_following_with_noise_never_chatters(samples):
    """Gap within +/-10 % of d_desire, small relative speed and demand: at most the one entry switch."""
    s, switches = SwitchState(False), 0
    for gap_frac, rel, a in samples:
        nxt = step_switch(_sit(D_DES * gap_frac, rel, a, 0.0), SW, s)
        switches += nxt.distance_control != s.distance_control
        s = nxt
    assert switches <= 1


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.floats(1.0, 1.12), st.floats(0.7, 1.3), st.floats(-0.08, 0.08)), min_size=50,
                max_size=300))
def test_noise_about_the_velocity_criterion_does_not_flap_the_mode(samples):
    """Between d_desire and L_desire, the lead about lead_faster_mps faster and distance control asking
    about 0: radar and demand noise, at most the one switch the criterion is for."""
    s, switches = SwitchState(True), 0
    for gap_frac, rel_frac, a in samples:
        nxt = step_switch(_sit(D_DES * gap_frac, SW.lead_faster_mps * rel_frac, a, 1.0, 0.0), SW, s)
        switches += nxt.distance_control != s.distance_control
        s = nxt
    assert switches <= 1


def test_the_velocity_criterion_acts_inside_l_desire_only():
    beyond = _sit(1.2 * D_DES * SW.t_safety, rel=SW.lead_faster_mps + 1.0, a_follow=-0.3, a_cruise=1.0)
    assert not step_switch(beyond, SW, SwitchState(False)).lead_pulls_away


@settings(max_examples=300, deadline=None)
@given(st.floats(0.3, 4.0), st.floats(-10.0, 10.0), st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.floats(-3.0, 3.0),
       st.booleans(), st.booleans(), st.booleans())
def test_a_situation_that_stays_gives_a_decision_that_stays(gap_frac, rel, a_follow, a_cruise, a_prev, stopped, dist,
                                                            armed):
    """Hysteresis everywhere: whatever the start, the same situation settles after one change at most."""
    x = dataclasses.replace(_sit(D_DES * gap_frac, rel, a_follow, a_cruise, a_prev), stopped=stopped)
    states = [SwitchState(dist, armed)]
    for _ in range(4):
        states.append(step_switch(x, SW, states[-1]))
    flips = sum(a.distance_control != b.distance_control for a, b in zip(states[1:], states[2:]))
    assert flips == 0


SAFE = SafetyParams()


def test_ttc_and_the_warning_comes_before_the_emergency_brake():
    assert ttc_s(20.0, -10.0) == 2.0 and ttc_s(20.0, 0.0) == math.inf
    fcw, aeb, s = step_safety(20.0, -20.0 / (SAFE.fcw_ttc_s - 0.1), 20.0, False, False, SAFE, TICK, SafetyState())
    assert fcw and not aeb
    fcw, aeb, s = step_safety(20.0, -20.0 / (SAFE.aeb_ttc_s - 0.1), 20.0, False, False, SAFE, TICK, s)
    assert fcw and aeb
    # Emergency braking holds on while TTC is short, and ends once the car has stopped.
    fcw, aeb, s = step_safety(10.0, -10.0 / (SAFE.aeb_release_ttc_s - 0.5), 10.0, False, False, SAFE, TICK, s)
    assert aeb
    _, aeb, s = step_safety(3.0, -0.05, 0.05, True, False, SAFE, TICK, s)
    assert not aeb


def test_the_warning_is_held_and_the_accelerator_overrides():
    _, _, s = step_safety(10.0, -10.0 / 2.0, 15.0, False, False, SAFE, TICK, SafetyState())
    fcw, _, s = step_safety(10.0, 0.0, 15.0, False, False, SAFE, TICK, s)
    assert fcw  # held on although the threat is gone ...
    for _ in range(int(SAFE.fcw_hold_s / TICK) + 1):
        fcw, _, s = step_safety(10.0, 0.0, 15.0, False, False, SAFE, TICK, s)
    assert not fcw  # ... for fcw_hold_s
    fcw, aeb, _ = step_safety(5.0, -10.0, 15.0, False, True, SAFE, TICK, SafetyState())
    assert not fcw and not aeb
    _, aeb, _ = step_safety(5.0, -10.0, 0.5, False, False, SAFE, TICK, SafetyState())
    assert not aeb  # below min_speed_mps: parking manoeuvres are not emergencies


# --- the stack: stop & go and the fault handover -------------------------------------------------------------

def _inputs(speed, gap=None, rel=0.0, accel=0.0, resume=False, fault=FaultReason.NONE):
    radar = () if gap is None else (RadarObject(gap, rel, 0.0, 1),)
    drv = DriverInputs(main_switch=True, set_button=False, resume_button=resume, set_speed_request_mps=15.0,
                       time_gap_s=1.5)
    src = FaultSource.NONE if fault == FaultReason.NONE else FaultSource.RADAR
    return EcuInputs(speed, accel, drv, radar, (), fault, src)


def _engaged_stack():
    stack = AccStack(EcuParams(), TICK)
    s = stack.initial_state()
    press = dataclasses.replace(_inputs(5.0, 15.0), driver=dataclasses.replace(_inputs(5.0).driver, set_button=True))
    _, s = stack.step(press, s)
    return stack, s


def _stop_behind_lead(stack, s, seconds):
    out = None
    for _ in range(int(seconds / TICK)):
        out, s = stack.step(_inputs(0.0, 5.0, 0.0), s)
    return out, s


def _lead_drives_off(stack, s, seconds, resume_at=None):
    """The lead pulls away at 2 m/s; ego stays put unless the brake is released."""
    out, released = None, None
    for k in range(int(seconds / TICK)):
        resume = resume_at is not None and resume_at <= k * TICK < resume_at + 0.1
        out, s = stack.step(_inputs(0.0, 5.0 + 2.0 * k * TICK, 2.0, resume=resume), s)
        if released is None and out.mode is not Mode.STANDSTILL:
            released = k * TICK
    return out, s, released


def test_a_short_stop_resumes_by_itself_when_the_lead_drives_off():
    stack, s = _engaged_stack()
    out, s = _stop_behind_lead(stack, s, 1.0)
    assert out.mode is Mode.STANDSTILL and out.brake_active and out.brake_bar >= stack.params.modes.standstill_hold_bar
    assert not out.throttle_active
    out, s, released = _lead_drives_off(stack, s, 3.0)
    assert released is not None and released < 1.5 and out.mode is Mode.FOLLOW


def test_after_a_long_stop_only_the_drivers_resume_releases_the_hold():
    stack, s = _engaged_stack()
    _, s = _stop_behind_lead(stack, s, stack.params.modes.auto_resume_s + 1.0)
    out, s2, released = _lead_drives_off(stack, s, 4.0)
    assert released is None and out.mode is Mode.STANDSTILL and out.brake_active
    out, _, released = _lead_drives_off(stack, s, 4.0, resume_at=2.0)
    assert released is not None and released >= 2.0 and out.mode is Mode.FOLLOW


def test_a_fault_closes_the_throttle_and_ramps_the_brake_out():
    stack, s = _engaged_stack()
    # Braking hard behind a slower lead ...
    for _ in range(200):
        out, s = stack.step(_inputs(15.0, 15.0, -5.0, accel=-1.5), s)
    assert out.brake_active and out.brake_bar > 5.0
    bar0 = out.brake_bar
    # ... then the radar fails: FAULT, take-over request, throttle off, brake ramped at the calibrated rate.
    ramp = stack.params.modes.fault_brake_ramp_bar_per_s
    bars = []
    for _ in range(int(bar0 / ramp / TICK) + 20):
        out, s = stack.step(_inputs(15.0, fault=FaultReason.INPUT_STALE, accel=-1.5), s)
        assert out.mode is Mode.FAULT and out.take_over_request and not out.throttle_active
        bars.append(out.brake_bar)
    steps = [a - b for a, b in zip(bars, bars[1:])]
    assert bars[0] > bar0 - 2 * ramp * TICK  # no sudden release
    assert max(steps) <= ramp * TICK + 1e-9 and bars[-1] == 0.0


def test_a_stopped_car_stays_held_through_a_fault():
    stack, s = _engaged_stack()
    _, s = _stop_behind_lead(stack, s, 1.0)
    for _ in range(300):
        out, s = stack.step(_inputs(0.0, fault=FaultReason.E2E_CRC), s)
    assert out.mode is Mode.FAULT and out.brake_active and out.brake_bar >= stack.params.modes.standstill_hold_bar
