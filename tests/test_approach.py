"""The approach bound: its shape, and closing in from 150 m with every upper design in SIL."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from acc_ecu.approach import bound_approach
from acc_ecu.params import ApproachParams, EcuParams
from acc_ecu.upper import REGISTRY
from conftest import lead_ahead_scenario, sil_summary

AP = ApproachParams()
D_DES, JERK = 35.0, EcuParams().limits.jerk_max_mps3


def approach_demand(gap: float, rel: float, d_des: float, a_prev: float, jerk: float, p: ApproachParams) -> float:
    """The bound alone: what it leaves of a demand far above it."""
    return bound_approach(100.0, gap, rel, d_des, a_prev, jerk, p)


def bound(gap: float, rel: float, a_prev: float = -AP.decel_mps2) -> float:
    return approach_demand(gap, rel, D_DES, a_prev, JERK, AP)


def test_no_bound_unless_closing_faster_than_the_margin_beyond_the_gap():
    assert bound(30.0, +2.0) == 100.0  # the lead pulls away
    assert bound(D_DES + 20.0, -0.5) == 100.0  # closing slowly
    assert bound(D_DES, -3.0) == 100.0  # at the gap and inside it the distance controller acts alone
    assert bound(D_DES - 3.0, -5.0) == 100.0


@pytest.mark.parametrize("frac", [0.1, 0.5, 0.9])
def test_the_bound_fades_in_over_the_last_metres_before_the_gap(frac):
    room, a_follow = frac * AP.fade_m, 0.5
    unfaded = bound_approach(a_follow, D_DES + room, -6.0, D_DES, 0.0, JERK, dataclasses.replace(AP, fade_m=0.1))
    assert unfaded < a_follow - 1.0
    faded = bound_approach(a_follow, D_DES + room, -6.0, D_DES, 0.0, JERK, AP)
    assert faded == pytest.approx(a_follow + frac * (unfaded - a_follow))


@pytest.mark.parametrize("room", [5.0, 40.0, 120.0])
def test_on_the_planned_parabola_it_brakes_at_the_planned_deceleration(room):
    closing = math.sqrt(2.0 * AP.decel_mps2 * room) + AP.closing_margin_mps
    assert bound(D_DES + room, -closing) == pytest.approx(-AP.decel_mps2, abs=1e-9)


def test_far_away_and_closing_slowly_it_does_not_bind():
    assert bound(150.0, -6.0, a_prev=2.0) > 5.0  # well inside the parabola


def test_still_accelerating_it_starts_braking_earlier():
    """Swinging the demand from +1 to -a_app under the jerk limit adds closing speed: the plan leaves room."""
    closing = math.sqrt(2.0 * AP.decel_mps2 * 40.0) + AP.closing_margin_mps
    on_parabola = bound(D_DES + 40.0, -closing)
    assert bound(D_DES + 40.0, -closing, a_prev=1.0) < on_parabola - 1.0


@settings(max_examples=300, deadline=None)
@given(st.floats(0.0, 200.0), st.floats(-30.0, 1.0), st.floats(5.0, 60.0), st.floats(-2.5, 2.5),
       st.floats(-2.5, 2.5))
def test_continuous(gap, rel, d_des, a_prev, a_follow):
    """No jumps, in particular not at d_desire and at the closing margin, where the bound fades: noise
    about either would make the demand chatter."""
    a = bound_approach(a_follow, gap, rel, d_des, a_prev, JERK, AP)
    for g, r, d, ap in ((gap + 1e-4, rel, d_des, a_prev), (gap, rel - 1e-4, d_des, a_prev),
                        (gap, rel, d_des + 1e-4, a_prev), (gap, rel, d_des, a_prev + 1e-4)):
        assert abs(bound_approach(a_follow, g, r, d, ap, JERK, AP) - a) < 0.05  # steep only where sqrt(room) is


@pytest.mark.parametrize("rel", [-1.0, -1.0 - 1e-6])
def test_no_jump_at_the_closing_margin(rel):
    """The case that found the jump: accelerating hard, 3 m beyond the gap, closing right at the margin."""
    assert bound_approach(0.3, D_DES + 3.0, rel, D_DES, 2.45, JERK, AP) == pytest.approx(0.3, abs=1e-4)


@settings(max_examples=300, deadline=None)
@given(st.floats(1.0, 200.0), st.floats(-30.0, -1.01), st.floats(5.0, 60.0), st.floats(-2.5, 2.5))
def test_closing_faster_or_closer_never_allows_more(gap, rel, d_des, a_prev):
    """Beyond the fade, where the bound is whole."""
    gap += d_des + AP.fade_m + 0.5
    a = approach_demand(gap, rel, d_des, a_prev, JERK, AP)
    assert approach_demand(gap, rel - 0.5, d_des, a_prev, JERK, AP) <= a + 1e-9
    assert approach_demand(gap - 0.5, rel, d_des, a_prev, JERK, AP) <= a + 1e-9


@pytest.mark.parametrize("controller", list(REGISTRY))
def test_closing_in_from_150m_on_a_slower_lead_settles_without_undershoot(network, tmp_path, controller):
    """Ego accelerates toward its set speed, then brakes at the comfort limit at most and stops closing at the gap.

    Measured without the approach bound: gap down to 24 m (lqr) and to 8 m with the AEB firing (mpc,
    robust); with it, 25.6-26.0 m against 26.0 m desired, one mode switch, no FCW, for every design.
    """
    s, _ = sil_summary(network, lead_ahead_scenario(tmp_path, 40.0, 150.0, 14.0), EcuParams(controller=controller))
    assert not s["collision"] and s["fcw_count"] == 0 and s["aeb_count"] == 0
    assert s["min_gap_m"] > 0.95 * (1.5 * 14.0 + EcuParams().spacing.d0_m)
    assert s["mode_switches"] == 1
    assert s["iso15622"]["decel_ok"] and s["iso15622"]["jerk_ok"]
