"""Data-based Q-function controller [report: Data based upper controller, eqs. 35-65].

Policy iteration on a quadratic Q-function learned online (the report follows
Watkins' Q-function and Bradtke's Q-learning for LQR): the Q-function of the
current policy K is fitted by least squares to the temporal-difference equation
(eqs. 46-51) over a sliding window of measured transitions, with ridge
regularisation (eq. 63) and standardised features (eq. 65); the greedy policy
of the fit (eqs. 42-44) becomes the next K, unless a safeguard refuses it. The
cost is the LQR's r = x'Qx + u'Ru, so on the design model the policy converges
to the LQR gain (tested). On the simulated car it does not settle: the learned
gain wanders from update to update (the car's dynamics below the three-state
basis, sensor noise and the lead's motion all enter the fit), while the
safeguards keep every accepted policy stabilising for the design model.

Three choices the report does not make, each because its version fails here:
- The controller samples and learns every ``sample_period_s`` (0.1 s), holding
  u in between: the TD equation needs transitions under one constant input, and
  per 10 ms tick the radar's 50 ms hold makes the measured gap change by steps
  larger than its true change. K is therefore the gain for the ZOH model at that
  period (``lqr_gain(params, period_s, ...)`` is its LQR counterpart).
- The fit uses phi(x, u) as instruments (LSTD) by default: the report's normal
  equations are biased by any noise in x_next, which is also in the regressors.
- Transitions are corrected to a lead at constant speed (``steady_lead``): the
  lead's acceleration drives the state but is no part of the Q-function, and
  unremoved it dominates the fit. The correction uses only the kinematics that
  define d_err and v_rel (the disturbance column of eq. 15) and the measured speeds.

Conventions: x = [d_err, v_rel, a_f], u = a_des, u = -K x (the report writes u = K x).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from acc_ecu.params import EcuParams
from acc_ecu.upper import FollowState
from acc_ecu.upper.lqr import lqr_gain
from acc_ecu.upper.model import discrete

# Probing frequencies: incommensurate, spread over the band the closed loop responds in
# (poles from about 0.5 s to 2 s), well below the 5 Hz Nyquist rate of the 0.1 s sampling,
# and four of them: excitation of order 8, enough for a quadratic in the 4 variables [x, u].
PROBE_HZ = (0.11, 0.29, 0.63, 1.37)


def basis(z: np.ndarray) -> np.ndarray:
    """phi(x, u) of eq. 40 for rows z = [x1, x2, x3, u]; column i is the feature of omega_i."""
    x1, x2, x3, u = np.moveaxis(np.asarray(z, dtype=float), -1, 0)
    return np.stack([np.ones_like(x1), x1 * x1, x1 * x2, x1 * x3, x1 * u,
                     x2 * x2, x2 * x3, x2 * u, x3 * x3, x3 * u, u * u], axis=-1)


def greedy_gain(omega: np.ndarray) -> np.ndarray:
    """K of u = -K x minimising omega' phi(x, u) over u (eqs. 42-44).

    dQ/du = w4 x1 + w7 x2 + w9 x3 + 2 w10 u = 0 gives K = [w4, w7, w9] / (2 w10);
    the report's eq. 44 is its negative, as it writes u = K x. A minimum only if w10 > 0.
    """
    return np.array([omega[4], omega[7], omega[9]]) / (2.0 * omega[10])


def evaluate_policy(window: np.ndarray, k: np.ndarray, q: np.ndarray, r: float,
                    ridge_lambda: float, instrumental: bool) -> tuple[np.ndarray, float]:
    """omega of the Q-function of u = -K x from transitions (rows [x, u, x_next]), and the condition number.

    Solves omega'(phi(x, u) - phi(x', -K x')) = r(x, u) (eq. 47), the features
    standardised (eq. 65), with ridge lambda (eq. 63) relative to a standardised
    feature's variance, and maps omega back to the unscaled features. The
    constant feature cancels in the difference; in its place the fit has an
    unpenalised intercept, omega_0: the average cost per sample (eq. 35 is an
    average), which takes the share of the cost that noise adds.

    ``instrumental``: multiply the equations by phi(x, u), known before the
    noise in x_next happens, instead of by the regressors (the report's eq. 63),
    which contain that noise and so bias the fit; without noise both agree.
    The condition number is that of the standardised (instrument x regressor)
    correlation matrix, the measure of excitation: infinite when a feature is constant.
    """
    x, u, x_next = window[:, :3], window[:, 3], window[:, 4:]
    phi = basis(np.column_stack([x, u]))[:, 1:]
    d = phi - basis(np.column_stack([x_next, -x_next @ k]))[:, 1:]
    y = np.einsum("ij,jk,ik->i", x, q, x) + r * u * u
    inst = phi if instrumental else d
    mean, std, inst_std = d.mean(axis=0), d.std(axis=0), inst.std(axis=0)
    if not (np.all(std > 0.0) and np.all(inst_std > 0.0)):
        return np.full(11, np.nan), np.inf
    s = (d - mean) / std
    z = (inst - inst.mean(axis=0)) / inst_std
    corr = z.T @ s / len(s)
    beta = np.linalg.solve(corr + ridge_lambda * np.eye(10), z.T @ (y - y.mean()) / len(s))
    w = beta / std
    return np.concatenate([[y.mean() - w @ mean], w]), float(np.linalg.cond(corr))


@dataclass(frozen=True, slots=True)
class QlearnState:
    k: tuple[float, float, float]   # the policy in use: the last accepted one
    window: np.ndarray              # (N, 7) read-only ring of [x, u, x_next]; rows from `samples` on unused
    tick: int = 0                   # ECU ticks since the target was acquired
    samples: int = 0                # transitions recorded so far
    start: tuple[float, float, float, float] | None = None  # x and own speed at the last sampling instant
    u_out: float = 0.0              # the output, held until the next sampling instant
    u_applied: float | None = None  # what the stack applied this period (None before its first tick)
    clean: bool = True              # ... the same value every tick (else the transition is not used)
    updates: int = 0                # accepted policy updates
    last_update: str = ""           # the last update's outcome: "accepted" or why it was refused


class QlearnController:
    name = "qlearn"

    def __init__(self, params: EcuParams, tick_s: float, time_gap_s: float):
        self.p = params.qlearn
        w = params.lqr
        self.q, self.r = w.q_matrix(), w.r
        self.ticks_per_sample = max(1, round(self.p.sample_period_s / tick_s))
        self.period_s = self.ticks_per_sample * tick_s
        sys = discrete(time_gap_s, params.plant, self.period_s)
        self.g, self.h = sys.A, sys.B[:, :1]
        # The state change per unit change of the lead's speed over one period (it is L w of eq. 15).
        self.x_per_lead_dv = sys.B[:, 1] / self.period_s
        gain = self.p.initial_gain_scale * lqr_gain(params, self.period_s, time_gap_s)
        self.k0 = tuple(float(v) for v in gain)
        self.rho_max = float(np.exp(-self.period_s / self.p.slowest_time_constant_s))
        self._probe_rad = 2.0 * np.pi * tick_s * np.array(PROBE_HZ)
        empty = np.zeros((self.p.window_samples, 7))
        empty.setflags(write=False)
        self._empty = empty

    def initial_state(self) -> QlearnState:
        return QlearnState(self.k0, self._empty)

    def probe(self, tick: int) -> float:
        """The excitation added to u: a sum of sines of the tick count, peaking at most at the amplitude."""
        return self.p.probe_amplitude_mps2 / len(PROBE_HZ) * float(np.sum(np.sin(self._probe_rad * tick)))

    def update(self, window: np.ndarray, k: np.ndarray) -> tuple[np.ndarray | None, str]:
        """One policy iteration: the improved gain, or None and why the current one stays."""
        omega, cond = evaluate_policy(window, k, self.q, self.r, self.p.ridge_lambda, self.p.instrumental)
        if not cond <= self.p.max_condition:
            return None, "ill-conditioned"
        if not omega[10] > 0.0:
            return None, "not convex in u"
        k_new = greedy_gain(omega)
        if np.max(np.abs(np.linalg.eigvals(self.g - self.h @ k_new[None, :]))) >= self.rho_max:
            return None, "destabilising"
        if np.linalg.norm(k_new - k) > self.p.max_gain_change * np.linalg.norm(k):
            return None, "step too large"
        return k_new, "accepted"

    def step(self, x: FollowState, s: QlearnState) -> tuple[float, QlearnState]:
        u_applied, clean = s.u_applied, s.clean
        if s.start is not None:  # u_prev: what the stack applied during the tick that just ended
            if u_applied is None:
                u_applied = x.u_prev_mps2
            clean = clean and x.u_prev_mps2 == u_applied and not x.held  # a held input did not act
        if s.tick % self.ticks_per_sample:
            return s.u_out, QlearnState(s.k, s.window, s.tick + 1, s.samples, s.start, s.u_out, u_applied, clean,
                                        s.updates, s.last_update)
        xv = np.array([x.d_err_m, x.v_rel_mps, x.a_f_mps2])
        window, samples = s.window, s.samples
        if s.start is not None and clean:
            x_next = xv
            if self.p.steady_lead:
                x_next = xv - self.x_per_lead_dv * ((x.v_rel_mps + x.speed_mps) - (s.start[1] + s.start[3]))
            window = window.copy()
            window[samples % len(window)] = (*s.start[:3], u_applied, *x_next)
            window.setflags(write=False)
            samples += 1
        k, updates, last = s.k, s.updates, s.last_update
        if samples >= len(window) and (s.tick // self.ticks_per_sample) % self.p.update_every_samples == 0:
            k_new, last = self.update(window, np.array(k))
            if k_new is not None:
                k, updates = tuple(float(v) for v in k_new), updates + 1
        u = float(-(k[0] * xv[0] + k[1] * xv[1] + k[2] * xv[2])) + self.probe(s.tick)
        return u, QlearnState(k, window, s.tick + 1, samples, (x.d_err_m, x.v_rel_mps, x.a_f_mps2, x.speed_mps),
                              u, None, True, updates, last)
