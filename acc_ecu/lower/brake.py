"""Brake controller: incremental PID on brake pressure [report: Brake Controller, eqs. 69-75].

    du_k = K_p (e_k - e_{k-1} + T/T_i e_k + T_d/T (e_k - 2 e_{k-1} + e_{k-2}))       (75)

with e = a_real - a_des: the car decelerating less than asked wants more pressure. The sum of
the increments is the feedback part; on top comes the ECU's vehicle model's pressure for a_des
(the deceleration beyond coasting over the brake gain). Saturation, a rate limit, and
anti-windup by conditional integration: the integral increment K_p T/T_i e_k is not
accumulated while the command is clipped (saturation or rate limit) in the direction the
error pushes. The proportional and derivative increments always are: they sum to K_p e_k and
K_p T_d/T (e_k - e_{k-1}), bounded by the error, so the sum stays the positional PID of eq. 69
with a held integral instead of losing its proportional part to the clip (which, braking
hard from a large first error, would leave the car under-braked until the integral caught
up). In emergency braking: no rate limit and the AEB pressure ceiling.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from acc_ecu.lower.filters import limit
from acc_ecu.params import EcuParams


class BrakeState(NamedTuple):
    """The defaults are the start after a reset: brake released, no error history (e_0 = e_-1 = 0)."""

    feedback_bar: float = 0.0  # sum of the increments
    pressure_bar: float = 0.0  # last command: the rate limiter's start, the handover ramp's too
    e1_mps2: float = 0.0
    e2_mps2: float = 0.0


class BrakeController:
    def __init__(self, params: EcuParams, tick_s: float):
        b, vm = params.brake, params.vehicle_model
        self.p, self.tick_s = b, tick_s
        self._ff_bar_per_mps2 = b.feedforward * vm.mass_kg / vm.brake_force_per_bar_n
        self._ki, self._kd = tick_s / b.ti_s, b.td_s / tick_s
        self._standstill_mps = params.modes.standstill_speed_mps
        self._aeb_max_bar = params.safety.aeb_pressure_max_bar

    def step(self, a_des_mps2: float, accel_mps2: float, speed_mps: float, coast_mps2: float,
             s: BrakeState, emergency: bool = False) -> tuple[float, BrakeState]:
        """Brake pressure for the demand and measured acceleration."""
        p = self.p
        # A stopped car cannot decelerate: no error to act on, so nothing winds up at standstill.
        e = 0.0 if speed_mps < self._standstill_mps else accel_mps2 - a_des_mps2
        du_pd = p.kp_bar_per_mps2 * (e - s.e1_mps2 + self._kd * (e - 2.0 * s.e1_mps2 + s.e2_mps2))
        du_i = p.kp_bar_per_mps2 * self._ki * e
        ff = self._ff_bar_per_mps2 * (coast_mps2 - a_des_mps2)
        max_step, hi = (math.inf, self._aeb_max_bar) if emergency else (p.rate_bar_per_s * self.tick_s,
                                                                         p.pressure_max_bar)
        raw = ff + s.feedback_bar + du_pd + du_i
        bar = limit(raw, s.pressure_bar, max_step, hi)
        if (raw - bar) * e > 0.0:  # clipped where the error pushes: the integral increment would wind up
            du_i = 0.0
        return bar, BrakeState(s.feedback_bar + du_pd + du_i, bar, e, s.e1_mps2)
