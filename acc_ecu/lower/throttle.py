"""Throttle controller: fuzzy gain-scheduled PID on the acceleration error [report: Throttle Controller].

    u = ff + k_p e + I + k_d de/dt,   e = a_ref - a_real,   I += k_i e T

in throttle percent, k_p and k_i from the fuzzy scheduler (eqs. 66-68). The feed-forward ``ff``
is the ECU's vehicle model's throttle for a_des, so the PID only corrects what the model gets
wrong (mass, drag, grade) instead of finding the whole throttle by integration. For the same
reason its error is taken against a_ref, a_des through the model's powertrain dead time and
lag, the acceleration the feed-forward is expected to give by now, not against a_des itself:
the car cannot follow a_des for the first 0.1 s, and a PID acting on that gap would add its
own throttle to the feed-forward's and overshoot when both arrive (27 % for a +1 m/s^2 step
on vehicle_sim, 2 % with a_ref). With the model's dead time and lag 0, e is the report's
a_des - a_real. Integrating k_i e (not k_i times the integral of e) keeps the command
continuous when k_i changes. Saturation to 0-100 %, a rate limit, and conditional
integration against windup: the integral is held while the command is clipped in the
direction the error pushes it.
"""

from __future__ import annotations

from typing import NamedTuple

from acc_ecu.lower.filters import DelayLag, DelayLagState, limit
from acc_ecu.lower.fuzzy import FuzzyGainScheduler
from acc_ecu.params import EcuParams


class ThrottleState(NamedTuple):
    """The defaults are the bumpless start: no integral, throttle closed, no previous error, and
    the reference model (``DelayLag`` state) starting at the measured acceleration."""

    integral_pct: float = 0.0
    throttle_pct: float = 0.0
    e_prev_mps2: float | None = None
    reference: DelayLagState | None = None
    kp_pct_per_mps2: float = 0.0     # the gains the fuzzy scheduler chose at the last step (measured over XCP)
    ki_pct_per_mps2s: float = 0.0


class ThrottleController:
    def __init__(self, params: EcuParams, tick_s: float):
        self.p, self.vm, self.tick_s = params.throttle, params.vehicle_model, tick_s
        self.fuzzy = FuzzyGainScheduler(params.throttle)
        self.reference = DelayLag(self.vm.powertrain_delay_s, self.vm.powertrain_lag_s, tick_s)

    def feedforward_pct(self, a_des_mps2: float, speed_mps: float, coast_mps2: float) -> float:
        """The model's throttle for a_des: the force beyond coasting over the force the pedal spans."""
        vm = self.vm
        return self.p.feedforward * 100.0 * vm.mass_kg * (a_des_mps2 - coast_mps2) / vm.pedal_span_n(speed_mps)

    def step(self, a_des_mps2: float, accel_mps2: float, speed_mps: float, coast_mps2: float,
             s: ThrottleState) -> tuple[float, ThrottleState]:
        """Throttle percent for the (filtered) demand and measured acceleration."""
        p, dt = self.p, self.tick_s
        ref = self.reference.initial_state(accel_mps2) if s.reference is None else s.reference
        a_ref, ref = self.reference.step(a_des_mps2, ref)
        e = a_ref - accel_mps2
        de = 0.0 if s.e_prev_mps2 is None else (e - s.e_prev_mps2) / dt
        kp, ki = self.fuzzy.gains(e, de)
        integral = s.integral_pct + ki * e * dt
        raw = self.feedforward_pct(a_des_mps2, speed_mps, coast_mps2) + kp * e + integral + p.kd_pct_s_per_mps2 * de
        pct = limit(raw, s.throttle_pct, p.rate_pct_per_s * dt, 100.0)
        if (raw - pct) * e > 0.0:  # clipped where the error pushes: integrating would only wind up
            integral = s.integral_pct
        return pct, ThrottleState(integral, pct, e, ref, kp, ki)

