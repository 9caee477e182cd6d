"""LQG [report: Kalman Filter, eqs. 25-30]: the LQR gain applied to Kalman-filtered states.

The filter predicts with the same ZOH model the gain is designed on (F = G,
B = H of eq. 15) driven by the input the stack actually applied last tick, and
updates with the measured x = [d_err, v_rel, a_f] (H = I, eq. 28). filterpy's
functional ``predict``/``update`` take and return (x, P), so the step stays pure:
the estimate and its covariance are the controller state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from filterpy.kalman import predict, update

from acc_ecu.params import EcuParams
from acc_ecu.upper import FollowState
from acc_ecu.upper.lqr import lqr_gain
from acc_ecu.upper.model import discrete


@dataclass(frozen=True, slots=True)
class LqgState:
    """Posterior estimate and covariance after this tick's update (new arrays each tick, never written to)."""

    x: np.ndarray
    p: np.ndarray


def noise_covariances(params: EcuParams, tick_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(Q_K, R) of eqs. 26-27 from the per-state sigmas in params.lqg."""
    g = params.lqg
    q = np.diag(np.square(np.array([g.proc_d_err_mps, g.proc_v_rel_mps2, g.proc_a_f_mps3]) * tick_s))
    r = np.diag(np.square([g.meas_d_err_m, g.meas_v_rel_mps, g.meas_a_f_mps2]))
    return q, r


class StateEstimator:
    """The Kalman filter of eqs. 25-30 on the design model; lqg and alqg both feed their gains from it."""

    def __init__(self, params: EcuParams, tick_s: float, time_gap_s: float):
        sys = discrete(time_gap_s, params.plant, tick_s)
        self.f = np.asarray(sys.A)
        self.b = np.asarray(sys.B)[:, 0]
        self.q, self.r = noise_covariances(params, tick_s)
        self.h = np.eye(3)

    def step(self, x: FollowState, state: LqgState | None) -> LqgState:
        """Predict with the applied input, update with this tick's measurement (the first one initialises)."""
        z = np.array([x.d_err_m, x.v_rel_mps, x.a_f_mps2])
        if state is None:
            return LqgState(z, self.r.copy())
        u = 0.0 if x.held else x.u_prev_mps2  # a held demand (brake hold, driver's pedal) did not act
        xe, p = predict(state.x, state.p, F=self.f, Q=self.q, u=u, B=self.b)
        xe, p = update(xe, p, z, self.r, H=self.h)
        return LqgState(xe, p)


class LqgController:
    name = "lqg"

    def __init__(self, params: EcuParams, tick_s: float, time_gap_s: float):
        self.estimator = StateEstimator(params, tick_s, time_gap_s)
        self.k = lqr_gain(params, tick_s, time_gap_s)

    def initial_state(self) -> None:
        return None  # the first measurement initialises the filter, with the sensor covariance

    def step(self, x: FollowState, state: LqgState | None) -> tuple[float, LqgState]:
        est = self.estimator.step(x, state)
        return -float(self.k @ est.x), est
