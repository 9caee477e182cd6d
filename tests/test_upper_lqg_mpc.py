"""The lqg and mpc upper controllers: the Kalman filter on the design model, the MPC's QP on
its own, and both in closed-loop SIL through the real codec, judged on ground truth."""

from __future__ import annotations

import dataclasses
import random

import numpy as np

from acc_ecu import upper
from acc_ecu.params import G_MPS2, EcuParams
from acc_ecu.upper import FollowState
from acc_ecu.upper.lqg import LqgController
from acc_ecu.upper.lqr import lqr_gain
from acc_ecu.upper.model import discrete
from acc_ecu.upper.mpc import NX, MpcController
from calibration.summary import ecu_series
from conftest import follow_scenario, sil_summary

TICK = 0.01
A_MAX = 0.25 * G_MPS2


def _with(controller: str, **block) -> EcuParams:
    p = dataclasses.replace(EcuParams(), controller=controller)
    return dataclasses.replace(p, **{controller: dataclasses.replace(getattr(p, controller), **block)}) if block else p


def _gap_error(data):
    t, gap, v = data.truth["t_s"], data.truth["gap_m"], data.truth["ego_speed_mps"]
    return t, gap - (1.5 * v + 5.0), v


class _Probe:
    """The real controller with every call recorded as (x, state in, a_des, state out): the stack's
    own inputs to it, in a real SIL run, without reconstructing them from the trace."""

    def __init__(self, inner):
        self.inner, self.name, self.calls = inner, inner.name, []

    def initial_state(self):
        return self.inner.initial_state()

    def step(self, x, state):
        a, new = self.inner.step(x, state)
        self.calls.append((x, state, a, new))
        return a, new


def _probed(network, monkeypatch, sc, name: str):
    probes: list[_Probe] = []

    def build(params, tick_s, time_gap_s):
        probes.append(_Probe(upper.REGISTRY[name](params, tick_s, time_gap_s)))
        return probes[-1]

    monkeypatch.setitem(upper.REGISTRY, "probed", build)
    s, data = sil_summary(network, sc, params=dataclasses.replace(EcuParams(), controller="probed"))
    assert len(probes) == 1  # one time-gap setting in these scenarios
    return s, data, probes[0].calls


# --- lqg -------------------------------------------------------------------------------------------

def test_kalman_filter_reduces_the_error_of_noisy_state_measurements():
    # The design model driven open loop by a known input, with an unmodelled lead acceleration
    # (what the process noise stands for) and Gaussian noise at the sensor sigmas on every state.
    params = EcuParams()
    ctrl = LqgController(params, TICK, 1.5)
    sys = discrete(1.5, params.plant, TICK)
    g, h, lead = sys.A, sys.B[:, 0], sys.B[:, 1]
    sigma = np.array([params.lqg.meas_d_err_m, params.lqg.meas_v_rel_mps, params.lqg.meas_a_f_mps2])
    rng = np.random.default_rng(11)
    x, u_prev, state = np.array([3.0, -1.0, 0.0]), 0.0, ctrl.initial_state()
    est_err, meas_err = [], []
    for k in range(4000):
        t = k * TICK
        z = x + rng.normal(0.0, sigma)
        _, state = ctrl.step(FollowState(z[0], z[1], z[2], 20.0, 30.0, u_prev), state)
        est_err.append(state.x - x)
        meas_err.append(z - x)
        u_prev = 0.8 * np.sin(2 * np.pi * t / 8.0)
        x = g @ x + h * u_prev + lead * 0.6 * np.sin(2 * np.pi * t / 20.0)
    est, meas = np.array(est_err)[200:], np.array(meas_err)[200:]  # after the first 2 s
    ratio = np.sqrt(np.mean(est ** 2, axis=0) / np.mean(meas ** 2, axis=0))
    # Measured: 0.09, 0.50, 0.42 of the measurement error for d_err, v_rel, a_f.
    assert np.all(ratio < [0.2, 0.7, 0.6]), ratio


def test_lqg_step_is_pure():
    ctrl = LqgController(EcuParams(), TICK, 1.5)
    x = FollowState(1.0, -0.5, 0.1, 20.0, 34.0, 0.2)
    _, s1 = ctrl.step(x, None)
    before = (s1.x.copy(), s1.p.copy())
    a, s2 = ctrl.step(x, s1)
    b, s3 = ctrl.step(x, s1)
    assert a == b and np.array_equal(s2.x, s3.x) and np.array_equal(s2.p, s3.p)
    assert np.array_equal(s1.x, before[0]) and np.array_equal(s1.p, before[1])  # the input state untouched


def test_lqg_follows_steadily_and_after_a_lead_speed_step(network, tmp_path):
    # Start 12.5 m farther back than desired; the lead holds 15 m/s.
    s, data = sil_summary(network, follow_scenario(tmp_path), params=_with("lqg"))
    t, err, v = _gap_error(data)
    assert np.max(np.abs(err[t > 30.0])) < 0.1  # measured 0.014 m
    assert np.max(np.abs(v[t > 30.0] - 15.0)) < 0.02  # measured 0.005 m/s
    # The lead steps down 15 -> 10 m/s within 2 s, with sensor noise.
    s, data = sil_summary(network, follow_scenario(tmp_path, gap=27.5, lead_end=10.0, noise="true"), params=_with("lqg"))
    t, err, _ = _gap_error(data)
    assert np.max(np.abs(err)) < 1.6 and np.max(np.abs(err[t > 30.0])) < 0.2  # measured 0.78, 0.03 m
    assert s["mode_switches"] == 0 and not s["collision"]


def test_lqg_smooths_the_noise_lqr_passes_on(network):
    """Judged on the demand: the car's own jerk is set by the lower loop (buffer-zone transitions)."""
    out = {}
    for name in ("lqr", "lqg"):
        s, data = sil_summary(network, "lead-sinusoidal-noisy", params=_with(name))
        req = ecu_series(data.frames, network, data.truth_meta["t0_epoch"])["ACC_STATUS"].values["AccelRequest"]
        out[name] = (s, float(np.std(np.diff(req))))
    # Measured: rms change of the demand per status frame 0.020 against 0.034 m/s^2.
    assert out["lqg"][1] < 0.75 * out["lqr"][1]
    assert out["lqg"][0]["rms_distance_error_m"] < 1.5 * out["lqr"][0]["rms_distance_error_m"]


# --- mpc -------------------------------------------------------------------------------------------

def test_mpc_follows_steadily(network, tmp_path):
    s, data = sil_summary(network, follow_scenario(tmp_path), params=_with("mpc"))
    t, err, v = _gap_error(data)
    assert np.max(np.abs(err[t > 30.0])) < 0.1  # measured 0.013 m
    assert np.max(np.abs(v[t > 30.0] - 15.0)) < 0.02  # measured 0.005 m/s
    assert not s["collision"] and s["actuator_overlap_ticks"] == 0


def test_mpc_after_a_lead_speed_step_keeps_its_limits_and_depends_only_on_its_inputs(network, tmp_path,
                                                                                      monkeypatch):
    s, data, calls = _probed(network, monkeypatch, follow_scenario(tmp_path, gap=27.5, lead_end=10.0, noise="true"), "mpc")
    t, err, _ = _gap_error(data)
    assert np.max(np.abs(err)) < 2.0 and np.max(np.abs(err[t > 30.0])) < 0.2  # measured 1.03, 0.025 m
    assert s["mode_switches"] == 0 and not s["collision"]

    jerk = EcuParams().mpc.jerk_max_mps3
    a = np.array([c[2] for c in calls])
    u_prev = np.array([c[0].u_prev_mps2 for c in calls])
    assert all(c[3].status == "solved" for c in calls)
    assert np.max(np.abs(a)) <= A_MAX
    assert np.max(np.abs(a - u_prev)) / TICK <= jerk + 1e-9
    assert np.max(np.abs(a - u_prev)) / TICK > 0.9 * jerk  # the limit was reached, so it was tested
    assert np.max(np.abs(a)) > 1.0  # and the step asked for real braking

    # A fresh controller (another osqp history) fed the recorded (x, state) in a shuffled order
    # gives the same a_des, bit for bit: nothing but the state carries over between calls.
    fresh = MpcController(EcuParams(), TICK, 1.5)
    order = list(range(0, len(calls), 7))
    random.Random(5).shuffle(order)
    assert all(fresh.step(calls[i][0], calls[i][1])[0] == calls[i][2] for i in order)


def test_mpc_resumes_from_standstill_when_the_lead_drives_off(network):
    # The stack reports 0 applied while it holds the car: a rate-limited demand must still reach
    # the resume threshold (it would not, counted from that 0).
    s, data = sil_summary(network, "stop-and-go-30kph", params=_with("mpc"))
    v = data.truth["ego_speed_mps"]
    assert s["mode_switches"] == 2  # follow -> standstill -> follow
    assert v[-1] > 7.5  # measured 8.34: following the lead at 8.33 m/s again
    assert not s["collision"]


def test_mpc_falls_back_to_lqr_when_the_qp_cannot_be_solved():
    ctrl = MpcController(EcuParams(), TICK, 1.5)
    # An applied input far outside the limits: the first move can meet neither the rate limit
    # from it nor the limits, so the QP is infeasible.
    odd = FollowState(2.0, -1.0, 0.0, 20.0, 33.0, u_prev_mps2=10.0)
    a, state = ctrl.step(odd, ctrl.initial_state())
    assert state.status.startswith("fallback: primal infeasible") and state.z is None
    assert a == A_MAX  # the LQR demand, clipped
    a, state = ctrl.step(FollowState(2.0, -1.0, 0.0, 20.0, 33.0, 0.0), state)  # and recovers
    assert state.status == "solved" and -0.025 - 1e-12 <= a < 0.0

    # Out of iterations: the LQR output is used and the iterate handed on, so the QP converges
    # over the next ticks.
    short = MpcController(_with("mpc", max_iter=30), TICK, 1.5)  # a cold start here takes 60
    x0 = np.array([2.0, -1.0, 0.2])
    a_lqr = -float(lqr_gain(EcuParams(), TICK, 1.5) @ x0)
    x = FollowState(*x0, 20.0, 30.0, a_lqr + 0.01)
    a, state = short.step(x, short.initial_state())
    assert state.status == "fallback: solved inaccurate" and state.z is not None  # stopped at 30 iterations
    assert a == a_lqr
    _, state = short.step(x, state)
    assert state.status == "solved"


def test_mpc_minimum_gap_holds_the_plan_off_the_lead():
    # Closing at 3 m/s at the desired gap, 35 m behind a lead at 17 m/s. With a lazy cost
    # (R 100x the default) the plan lets the gap fall to 0.85 d_des; a minimum of 0.9 d_des,
    # priced above its multiplier, makes it brake harder and keep nearly all of it.
    x = FollowState(0.0, -3.0, 0.0, 20.0, 35.0, 0.0)

    def plan(fraction):
        p = _with("mpc", min_gap_fraction=fraction, gap_slack_weight_per_m=1000.0)
        ctrl = MpcController(dataclasses.replace(p, lqr=dataclasses.replace(p.lqr, r=800.0)), TICK, 1.5)
        _, st = ctrl.step(x, ctrl.initial_state())
        assert st.status == "solved"
        n = ctrl.n
        d_err, v_rel = st.z[:NX * n].reshape(n, NX)[:, :2].T
        d_des = 1.5 * (x.speed_mps + x.v_rel_mps - v_rel) + 5.0
        return np.min((d_des - d_err) / d_des), np.min(st.z[NX * n:NX * n + n])

    free_ratio, free_u = plan(0.05)
    held_ratio, held_u = plan(0.9)
    assert free_ratio < 0.87  # measured 0.852
    assert held_ratio > 0.885  # measured 0.897
    assert held_u < free_u - 0.2  # measured -1.16 against -0.72 m/s^2
