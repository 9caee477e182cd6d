"""PID on distance error and relative speed [report: PID Controller].

    a_des = -kp * d_err + kv * v_rel - ki * integral(d_err)

Too close (d_err > 0) brakes, a faster lead (v_rel > 0) accelerates. The
derivative term acts on the measured relative speed, which is the rate of the
gap itself, instead of differencing the noisy distance error (the report's
reference [25] feeds relative velocity the same way). The integral only trims
what the lower controller and the model leave (grades, K_L != 1). Against
windup it is bounded, it integrates only near the set point (a 12.5 m closing
manoeuvre otherwise charges it and overshoots 0.8 m into the gap, measured in
SIL), and it is held while the stack did not apply our last demand (clipped at
+/-0.25 g, or cruise won the min-select) if integrating would push the demand
further from what was applied.
"""

from __future__ import annotations

from acc_ecu.params import EcuParams
from acc_ecu.upper import FollowState

_APPLIED_TOL_MPS2 = 1e-9  # the stack passes our demand through unchanged when it applies it


class PidController:
    name = "pid"

    def __init__(self, params: EcuParams, tick_s: float, time_gap_s: float):
        self.p, self.tick_s = params.pid, tick_s

    def initial_state(self) -> tuple[float, float | None]:
        """(integral term in m/s^2, our last demand; None before the first step)."""
        return 0.0, None

    def step(self, x: FollowState, state: tuple[float, float | None]) -> tuple[float, tuple[float, float]]:
        p = self.p
        i_term, last = state
        push = -p.ki_per_s3 * x.d_err_m * self.tick_s
        withheld = 0.0 if last is None else last - x.u_prev_mps2  # > 0: we asked for more than was applied
        unwinds = abs(withheld) <= _APPLIED_TOL_MPS2 or withheld * push < 0.0
        if unwinds and abs(x.d_err_m) < p.integral_band_m:
            i_term = min(p.integral_max_mps2, max(-p.integral_max_mps2, i_term + push))
        a_des = -p.kp_per_s2 * x.d_err_m + p.kv_per_s * x.v_rel_mps + i_term
        return a_des, (i_term, a_des)
