"""Constant-weight discrete LQR [report eqs. 22-24]: u = -K x with K from python-control."""

from __future__ import annotations

import control
import numpy as np

from acc_ecu.params import EcuParams
from acc_ecu.upper import FollowState
from acc_ecu.upper.model import discrete


def lqr_gain(params: EcuParams, tick_s: float, time_gap_s: float) -> np.ndarray:
    """Discrete-time gain for the ZOH model at this tick (the ECU runs discretely, so design discretely)."""
    sys = discrete(time_gap_s, params.plant, tick_s)
    h = sys.B[:, :1]
    w = params.lqr
    q = w.q_matrix()
    k, _, _ = control.dlqr(sys.A, h, q, np.array([[w.r]]))
    return np.asarray(k).ravel()


def feedback(k: tuple[float, float, float], d_err_m: float, v_rel_mps: float, a_f_mps2: float) -> float:
    """u = -K x, in this order of operations: ALQG reduced to LQR computes exactly LQR's output with it."""
    k1, k2, k3 = k
    return -(k1 * d_err_m + k2 * v_rel_mps + k3 * a_f_mps2)


class LqrController:
    name = "lqr"

    def __init__(self, params: EcuParams, tick_s: float, time_gap_s: float):
        self.k = tuple(float(v) for v in lqr_gain(params, tick_s, time_gap_s))

    def initial_state(self) -> None:
        return None

    def step(self, x: FollowState, state: None) -> tuple[float, None]:
        return feedback(self.k, x.d_err_m, x.v_rel_mps, x.a_f_mps2), state
