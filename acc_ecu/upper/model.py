"""The design model every upper controller shares: eq. 13, discretised by ZOH (eq. 15)."""

from __future__ import annotations

import control
import numpy as np

from acc_ecu.params import PlantParams


def continuous(time_gap_s: float, p: PlantParams) -> control.StateSpace:
    """x = [d_err, v_rel, a_f], u = a_des, w = a_p as a second input (eq. 13)."""
    a = np.array([[0.0, -1.0, time_gap_s],
                  [0.0, 0.0, -1.0],
                  [0.0, 0.0, -1.0 / p.t_l_s]])
    b = np.array([[0.0, 0.0],
                  [0.0, 1.0],
                  [p.k_l / p.t_l_s, 0.0]])
    return control.ss(a, b, np.eye(3), np.zeros((3, 2)))


def discrete(time_gap_s: float, p: PlantParams, tick_s: float) -> control.StateSpace:
    """x[k+1] = G x[k] + H u[k] + L w[k] (eq. 15); B columns are [H, L]."""
    return control.c2d(continuous(time_gap_s, p), tick_s, method="zoh")
