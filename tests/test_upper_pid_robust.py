"""The pid and robust upper controllers: their designs on the model, and closed loops in SIL.

Measured values (10 ms tick, tau_h 1.5 s) are quoted next to each threshold.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from acc_ecu.params import G_MPS2, EcuParams, PlantParams
from acc_ecu.upper import FollowState, UpperController
from acc_ecu.upper.lqr import LqrController
from acc_ecu.upper.model import discrete
from acc_ecu.upper.robust import RobustController, design
from conftest import follow_scenario, sil_summary
from hilbase.errors import UserError

TICK = 0.01
LIMIT = 0.25 * G_MPS2


def model_response(ctrl: UpperController, params: EcuParams, tick_s: float, time_gap_s: float,
                   gap_step_m: float = 0.0, lead_speed_step_mps: float = 0.0, horizon_s: float = 60.0,
                   lead_speed_mps: float = 15.0) -> tuple[np.ndarray, np.ndarray]:
    """Any upper controller in closed loop on the ZOH model of eq. 15, its demand clipped to the limits as the
    stack does: from rest, the desired gap steps up by ``gap_step_m`` (a reference step) and the lead's speed
    by ``lead_speed_step_mps`` (a disturbance). Returns (t_s, d_err_m)."""
    sys = discrete(time_gap_s, params.plant, tick_s)
    g, h = sys.A, sys.B[:, 0]
    lim = params.limits
    n = round(horizon_s / tick_s)
    x, u, state = np.array([gap_step_m, lead_speed_step_mps, 0.0]), 0.0, ctrl.initial_state()
    d_err = np.empty(n)
    for k in range(n):
        d_err[k] = x[0]
        v = lead_speed_mps + lead_speed_step_mps - x[1]
        gap = time_gap_s * v + params.spacing.d0_m + gap_step_m - x[0]
        u, state = ctrl.step(FollowState(x[0], x[1], x[2], v, gap, u), state)
        u = min(lim.a_max_mps2, max(lim.a_min_mps2, u))
        x = g @ x + h * u
    return np.arange(n) * tick_s, d_err


def settling_s(t_s: np.ndarray, err: np.ndarray, tol: float) -> float:
    """The first time after which |err| stays within tol (t_s[-1] if it never does)."""
    out = np.flatnonzero(np.abs(err) > tol)
    return 0.0 if out.size == 0 else float(t_s[min(out[-1] + 1, len(t_s) - 1)])


def _run(network, sc, controller):
    s, data = sil_summary(network, sc, params=dataclasses.replace(EcuParams(), controller=controller))
    t, gap, v = data.truth["t_s"], data.truth["gap_m"], data.truth["ego_speed_mps"]
    return s, data, t, gap - (1.5 * v + 5.0), v  # gap minus desired gap: negative = too close


@pytest.fixture(scope="module")
def offset_runs(network, tmp_path_factory):
    """Every controller from 12.5 m too far back (d_des = 27.5 m), the lead holding 15 m/s."""
    sc = follow_scenario(tmp_path_factory.mktemp("offset"))
    return {c: _run(network, sc, c) for c in ("pid", "robust", "lqr")}


@pytest.fixture(scope="module")
def lead_step_runs(network, tmp_path_factory):
    """At the desired gap; the lead brakes 15 -> 10 m/s in 2 s (2.5 m/s^2) at t = 3 s, with sensor noise."""
    sc = follow_scenario(tmp_path_factory.mktemp("step"), gap=27.5, lead_end=10.0, noise="true")
    return {c: _run(network, sc, c) for c in ("pid", "robust", "lqr")}


# --- pid -----------------------------------------------------------------------------------------

def test_pid_settles_to_the_desired_gap_without_winding_up(network, offset_runs):
    s, data, t, err, v = offset_runs["pid"]
    late = t > 30.0
    assert np.max(np.abs(err[late])) < 0.3  # measured 0.05 m
    assert np.max(np.abs(v[late] - 15.0)) < 0.05
    # The demand sat at +0.25 g at first; a wound-up integral would carry the car into the gap
    # (0.8 m without the integration band), ours stops 0.08 m short of it.
    assert np.min(err) > -0.3
    assert s["max_accel_mps2"] <= LIMIT + 0.3  # measured 2.57: the lag of the car's response, as lqr's 2.46
    assert not s["collision"] and s["actuator_overlap_ticks"] == 0


def test_pid_bounds_the_distance_error_after_a_lead_speed_step(network, lead_step_runs):
    s, data, t, err, _ = lead_step_runs["pid"]
    assert np.max(np.abs(err)) < 1.0  # measured 0.88 m (lqr 1.12 m): the 2 m/s^3 jerk limit, 40 bar/s
    assert np.max(np.abs(err[t > 30.0])) < 0.3  # measured 0.05 m
    assert s["min_accel_mps2"] >= -LIMIT - 0.3  # measured -1.94
    assert s["mode_switches"] == 0 and not s["collision"]


# --- robust: the design --------------------------------------------------------------------------

@pytest.mark.parametrize("time_gap_s", [0.8, 1.5, 3.0])
@pytest.mark.parametrize("tick_s", [0.01, 0.02])
def test_robust_design_solves_both_polynomial_equations_and_is_stable(time_gap_s, tick_s):
    ctrl = RobustController(EcuParams(), tick_s, time_gap_s)
    a, b, d, p, q = (getattr(ctrl.design, k) for k in "abdpq")
    # step 1: d(-s) d(s) = a(-s) a(s) + b(-s) b(s), d stable
    s = np.array([0.3, 1.7j, -2.0 + 0.5j, 4.0])
    at = lambda c, x: np.polyval(c, x)
    np.testing.assert_allclose(at(d, -s) * at(d, s), at(a, -s) * at(a, s) + at(b, -s) * at(b, s), rtol=1e-9)
    assert np.all(np.roots(d).real < 0.0)
    # step 2: a p + b q = d^2 with q of lower degree than p (C2 strictly proper)
    np.testing.assert_allclose(np.polyadd(np.polymul(a, p), np.polymul(b, q)), np.polymul(d, d),
                               rtol=1e-9, atol=1e-9)
    assert len(q) < len(p)
    # The discrete loop (ZOH plant, Tustin controller) is stable, and about as fast as d's slowest root:
    # its poles are d's roots twice, and a double root splits by the square root of the discretisation
    # error (measured: within 9 %, at tau_h 0.8 s and a 20 ms tick).
    poles = np.abs(ctrl.closed_loop_poles)
    assert np.all(poles < 1.0)
    assert np.log(np.max(poles)) / tick_s == pytest.approx(np.max(np.roots(d).real), rel=0.15)


def test_robust_design_reproduces_the_reports_printed_controller():
    # The report's P(s) = (0.12 s + 0.02143) / (s^3 + 0.1429 s^2) and its printed C1, C2.
    a, b = np.array([1.0, 0.1429, 0.0, 0.0]), np.array([0.12, 0.02143])
    dz = design(a, b)
    np.testing.assert_allclose(dz.d, [1.0, 0.6582, 0.2064, 0.0214], atol=1e-4)
    np.testing.assert_allclose(dz.p[:3], [1.0, 1.1731, 0.6785], atol=5e-4)  # ours 1.17357, 0.67842
    np.testing.assert_allclose(dz.q[1:], [0.2928, 0.0214], atol=1e-4)
    # Its p3 = 1.8137 and q0 = -10 (ours 0.0894, 1.0688) break a p + b q = d^2: misprints.
    printed = np.polyadd(np.polymul(a, [1.0, 1.1731, 0.6785, 1.8137]), np.polymul(b, [-10.0, 0.2928, 0.0214]))
    assert np.max(np.abs(printed - np.polymul(dz.d, dz.d))) > 0.1


def test_robust_refuses_a_plant_whose_lag_cancels_the_spacing_zero():
    # tau_h = T_L: b(s) = K_L/T_L (tau_h s + 1) and a(s) = s^2 (s + 1/T_L) share a root; eq. 16 needs them coprime.
    params = dataclasses.replace(EcuParams(), plant=PlantParams(t_l_s=1.5))
    with pytest.raises(UserError, match="not coprime"):
        RobustController(params, TICK, 1.5)


def test_robust_on_the_model_is_fast_on_a_reference_step_and_slow_on_the_lead():
    params = EcuParams()

    def run(ctrl, **kw):
        t, err = model_response(ctrl, params, TICK, 1.5, **kw)
        return settling_s(t, err, 0.05 * abs(sum(kw.values()))), np.max(np.abs(err))

    robust, lqr = RobustController(params, TICK, 1.5), LqrController(params, TICK, 1.5)
    # 20 m desired-gap step, the report's Fig. 7 case: robust 3.9 s, lqr 6.8 s to 5 %
    assert run(robust, gap_step_m=20.0)[0] < run(lqr, gap_step_m=20.0)[0] - 1.5
    # 1 m/s lead speed step: robust settles in 6.2 s with 1.0 m peak error, lqr 4.4 s and 0.28 m
    (t_r, e_r), (t_l, e_l) = run(robust, lead_speed_step_mps=1.0), run(lqr, lead_speed_step_mps=1.0)
    assert t_r > t_l + 1.0 and e_r > 2.5 * e_l


# --- robust: closed loop in SIL ------------------------------------------------------------------

def test_robust_follows_in_sil_but_answers_the_lead_much_later_than_lqr(network, offset_runs, lead_step_runs):
    for runs in (offset_runs, lead_step_runs):
        s, _, t, err, _ = runs["robust"]
        assert not s["collision"] and s["actuator_overlap_ticks"] == 0
        assert np.max(np.abs(err[t > 30.0])) < 0.3  # measured 0.01 m, 0.04 m
    # Closing a 12.5 m offset is a reference step, which robust answers faster on the model (test above).
    # In SIL the car's limits decide it: since the 2 m/s^3 demand jerk limit and the approach bound, robust
    # takes 9.3 s to within 0.5 m and lqr 5.5 s (4.5 s and 7.1 s with 2.5 m/s^3 and no bound), so the SIL
    # ranking is not asserted. The lead braking is what ACC faces: robust 4.2 m too close at worst, lqr
    # 1.1 m; and it gets back within 0.5 m later.
    peak = {c: np.max(np.abs(err)) for c, (_, _, t, err, _) in lead_step_runs.items()}
    settle = {c: settling_s(t, err, 0.5) for c, (_, _, t, err, _) in lead_step_runs.items()}
    assert peak["robust"] > 3.0 * peak["lqr"]
    assert settle["robust"] > settle["lqr"] + 1.0
