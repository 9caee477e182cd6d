"""The data-based Q-function controller: its algebra, its learning on the design model, its fallback, SIL."""

from __future__ import annotations

import dataclasses

import control
import numpy as np
import pytest
import scipy.linalg

from acc_ecu.params import G_MPS2, EcuParams
from acc_ecu.upper import FollowState
from acc_ecu.upper.lqr import lqr_gain
from acc_ecu.upper.model import discrete
from acc_ecu.upper.qlearn import QlearnController, basis, evaluate_policy, greedy_gain
from conftest import sil_summary

TICK = 0.01
GAP = 1.5


def _params(**qlearn) -> EcuParams:
    p = EcuParams()
    return dataclasses.replace(p, controller="qlearn", qlearn=dataclasses.replace(p.qlearn, **qlearn))


def _weights(p: EcuParams) -> tuple[np.ndarray, float]:
    return np.diag([p.lqr.q_d_err, p.lqr.q_v_rel, p.lqr.q_a_f]), p.lqr.r


def _zoh(p: EcuParams, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    sys = discrete(GAP, p.plant, period_s)
    return sys.A, sys.B[:, :1]


def _improved(g, h, q, r, k):
    """Model-based policy improvement (Hewer's step): the greedy gain for the cost-to-go of u = -K x."""
    p_k = scipy.linalg.solve_discrete_lyapunov((g - h @ k[None, :]).T, q + r * np.outer(k, k))
    return np.linalg.solve(r + h.T @ p_k @ h, h.T @ p_k @ g).ravel()


def test_basis_and_greedy_gain_recover_the_lqr_gain_from_its_q_function():
    # Q(x, u) = r(x, u) + (G x + H u)' P (G x + H u) with P the Riccati solution: its minimiser is the LQR gain.
    p = EcuParams()
    q, r = _weights(p)
    g, h = _zoh(p, TICK)
    k_lqr, s_ric, _ = control.dlqr(g, h, q, np.array([[r]]))
    rng = np.random.default_rng(0)
    z = rng.standard_normal((200, 4))
    xn = z[:, :3] @ g.T + z[:, 3:] @ h.T
    value = np.einsum("ij,jk,ik->i", z[:, :3], q, z[:, :3]) + r * z[:, 3] ** 2 + np.einsum("ij,jk,ik->i", xn, s_ric, xn)
    omega = np.linalg.lstsq(basis(z), value, rcond=None)[0]
    # Index convention of eq. 40: w4, w7, w9 multiply x1 u, x2 u, x3 u; w10 multiplies u^2.
    assert omega[10] == pytest.approx(r + (h.T @ s_ric @ h).item(), rel=1e-9)
    assert omega[[4, 7, 9]] == pytest.approx(2.0 * (h.T @ s_ric @ g).ravel(), rel=1e-9)
    assert greedy_gain(omega) == pytest.approx(np.asarray(k_lqr).ravel(), rel=1e-9)


@pytest.mark.parametrize("instrumental", [True, False])
def test_policy_evaluation_on_noise_free_transitions_is_the_exact_policy_improvement(instrumental):
    # Random transitions of the ZOH model; the fit of the Q-function of K (eq. 47, standardised, ridge ~ 0)
    # must give exactly Hewer's improvement of K, and the LQR gain must be its fixed point.
    p = EcuParams()
    q, r = _weights(p)
    g, h = _zoh(p, 0.1)
    rng = np.random.default_rng(1)
    x, u = rng.standard_normal((150, 3)), rng.standard_normal((150, 1))
    window = np.column_stack([x, u, x @ g.T + u @ h.T])
    k_lqr = lqr_gain(p, 0.1, GAP)
    for k in (2.0 * k_lqr, k_lqr):
        omega, cond = evaluate_policy(window, k, q, r, 0.0, instrumental)
        assert cond < 1e4  # i.i.d. excitation: well conditioned
        assert greedy_gain(omega) == pytest.approx(_improved(g, h, q, r, k), rel=1e-7)
        assert omega[0] == pytest.approx(0.0, abs=1e-6)  # no noise, no average cost left over
    assert greedy_gain(omega) == pytest.approx(k_lqr, rel=1e-7)


def _learn(p: EcuParams, duration_s: float, noise: float, lead_accel_mps2: float = 0.0, seed: int = 0):
    """The controller in the loop of the 10 ms ZOH model; the relative error of K after each accepted update."""
    ctrl = QlearnController(p, TICK, GAP)
    sys = discrete(GAP, p.plant, TICK)
    g, h, l = sys.A, sys.B[:, 0], sys.B[:, 1]
    k_lqr = lqr_gain(p, ctrl.period_s, GAP)
    rng = np.random.default_rng(seed)
    x, u, v_lead, s = np.array([3.0, -1.0, 0.0]), 0.0, 20.0, ctrl.initial_state()
    errors = [np.linalg.norm(np.array(s.k) - k_lqr) / np.linalg.norm(k_lqr)]
    for i in range(round(duration_s / TICK)):
        a_des, s2 = ctrl.step(FollowState(*x, v_lead - x[1], 30.0, u), s)
        if s2.updates > s.updates:
            errors.append(np.linalg.norm(np.array(s2.k) - k_lqr) / np.linalg.norm(k_lqr))
        s = s2
        u = min(p.limits.a_max_mps2, max(p.limits.a_min_mps2, a_des))
        a_lead = lead_accel_mps2 * np.cos(2.0 * np.pi * i * TICK / 20.0)  # the lead of Fig. 20: +/-3 m/s, 20 s
        x = g @ x + h * u + l * a_lead + noise * rng.standard_normal(3)
        v_lead += a_lead * TICK
    return np.array(errors), s, ctrl


def test_learned_policy_converges_to_the_lqr_gain_on_the_design_model():
    # Start from twice the LQR gain (stabilising, but 100 % off); 10 um-scale process noise per tick.
    p = _params(initial_gain_scale=2.0)
    g, h = _zoh(p, p.qlearn.sample_period_s)
    assert np.max(np.abs(np.linalg.eigvals(g - h @ (2.0 * lqr_gain(p, 0.1, GAP))[None, :]))) < 1.0
    errors, s, _ = _learn(p, 60.0, noise=1e-5)
    assert errors[0] == pytest.approx(1.0)
    assert errors[1] < 0.35  # the first policy iteration (model-based: 0.283; measured 0.27)
    assert errors[3] < 0.05 < errors[1]  # decreasing
    assert len(errors) > 30 and np.max(errors[-10:]) < 0.02  # measured at most 0.007 over seeds 0-3
    assert s.last_update == "accepted"


def test_transitions_corrected_to_a_steady_lead_learn_despite_the_lead_accelerating():
    # The sinusoidal lead of Fig. 20 (0.94 m/s^2 peak) drives the state; it is no part of the Q-function.
    p = _params(initial_gain_scale=2.0)
    corrected, _, _ = _learn(p, 60.0, noise=1e-5, lead_accel_mps2=0.94)
    assert np.max(corrected[-10:]) < 0.1  # measured 0.006 to 0.046 over seeds 0-3
    raw, s, _ = _learn(dataclasses.replace(p, qlearn=dataclasses.replace(p.qlearn, steady_lead=False)),
                       60.0, noise=1e-5, lead_accel_mps2=0.94)
    assert raw[-1] > 0.5  # measured 1.0: every fit refused, the initial policy kept


def test_a_window_without_excitation_keeps_the_last_stable_policy():
    # No probe and a state sitting at the equilibrium: every feature is constant, nothing can be learned.
    p = _params(probe_amplitude_mps2=0.0, initial_gain_scale=0.8)
    ctrl = QlearnController(p, TICK, GAP)
    s, u = ctrl.initial_state(), 0.0
    ticks = (p.qlearn.window_samples + 3 * p.qlearn.update_every_samples) * ctrl.ticks_per_sample
    for _ in range(ticks):
        u, s = ctrl.step(FollowState(0.0, 0.0, 0.0, 20.0, 35.0, u), s)
        assert u == 0.0
    assert s.samples > p.qlearn.window_samples
    assert s.last_update == "ill-conditioned" and s.updates == 0 and s.k == ctrl.k0
    # And an update on that window is refused as such, whatever the gain in use.
    assert ctrl.update(s.window, np.array(ctrl.k0)) == (None, "ill-conditioned")


def test_qlearn_follows_the_noisy_sinusoidal_lead_stably(network):
    s, data = sil_summary(network, "lead-sinusoidal-noisy", params=_params())
    assert not s["collision"] and s["actuator_overlap_ticks"] == 0
    assert s["mode_switches"] == 0 and s["following_s"] > 39.0  # followed throughout
    assert s["min_gap_m"] > 25.0  # measured 30.4 (lqr: 30.5)
    assert s["rms_distance_error_m"] < 1.0  # measured 0.31 (lqr: 0.36)
    assert max(s["max_accel_mps2"], -s["min_accel_mps2"]) < 0.25 * G_MPS2  # measured 1.14 m/s^2
    t, gap, v = data.truth["t_s"], data.truth["gap_m"], data.truth["ego_speed_mps"]
    late = t > 20.0  # learning has run from 15 s on: no drift
    assert np.max(np.abs(gap[late] - (GAP * v[late] + 5.0))) < 2.0  # measured 0.46 (lqr: 0.56)
