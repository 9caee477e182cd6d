"""Acceleration controller: the fuzzy-PID throttle and the incremental-PID brake behind one
:class:`~acc_ecu.lower.LowerController` [report: Lower Controller, Switching logic].

Per tick: the measured acceleration through its first-order low-pass, a_des through the
report's 2nd-order low-pass, then the switching between throttle and brake about the
coast-down line a_coast(v), the car's deceleration with the throttle closed and no brake:
throttle above a_coast + h, brake below a_coast - h, neither inside that buffer zone, so the
car does not shuffle between the two around the line. The controller not in use is reset,
so each starts bumpless (closed throttle, released brake, no integral) the next time.
"""

from __future__ import annotations

from typing import NamedTuple

from acc_ecu.lower import Actuation
from acc_ecu.lower.brake import BrakeController, BrakeState
from acc_ecu.lower.filters import LowPass1, LowPass2, LowPass2State
from acc_ecu.lower.throttle import ThrottleController, ThrottleState
from acc_ecu.params import EcuParams


class AccelState(NamedTuple):
    a_des_lpf: LowPass2State | None = None  # None: restart at the measured acceleration
    accel_mps2: float | None = None          # measured acceleration, low-passed; None: not yet
    throttle: ThrottleState = ThrottleState()
    brake: BrakeState = BrakeState()


class AccelerationController:
    """A :class:`~acc_ecu.lower.LowerController`."""

    def __init__(self, params: EcuParams, tick_s: float):
        self.params, self.tick_s = params, tick_s
        tp, vm = params.throttle, params.vehicle_model
        self._vm = vm
        self.a_des_lpf = LowPass2(tp.lpf_wn_rad_s, tp.lpf_zeta, tick_s)
        self.accel_lpf = LowPass1(tp.accel_filter_s, tick_s)
        self.throttle = ThrottleController(params, tick_s)
        self.brake = BrakeController(params, tick_s)
        self._h = params.switching.buffer_mps2
        self._v_closed = vm.throttle_v_closed

    def initial_state(self) -> AccelState:
        return AccelState()

    def coast_decel_mps2(self, speed_mps: float) -> float:
        """The switching line: -(drag + rolling resistance + engine drag) / m of the ECU's model (negative)."""
        return -self._vm.coast_force_n(speed_mps) / self._vm.mass_kg

    def step(self, a_des_mps2: float, speed_mps: float, accel_mps2: float, s: AccelState,
             emergency: bool = False) -> tuple[Actuation, AccelState]:
        accel = self.accel_lpf.step(accel_mps2, s.accel_mps2)
        coast = self.coast_decel_mps2(speed_mps)
        if emergency:  # a_des unfiltered to the brake; the low-pass restarts from the car afterwards
            bar, brake = self.brake.step(a_des_mps2, accel, speed_mps, coast, s.brake, emergency=True)
            return self._braking(bar), AccelState(None, accel, brake=brake)
        lpf = self.a_des_lpf.initial_state(accel) if s.a_des_lpf is None else s.a_des_lpf
        a_des, lpf = self.a_des_lpf.step(a_des_mps2, lpf)
        if a_des > coast + self._h:
            pct, throttle = self.throttle.step(a_des, accel, speed_mps, coast, s.throttle)
            return Actuation(self._vm.throttle_v(pct), True, 0.0, False), AccelState(lpf, accel, throttle)
        if a_des < coast - self._h:
            bar, brake = self.brake.step(a_des, accel, speed_mps, coast, s.brake)
            return self._braking(bar), AccelState(lpf, accel, brake=brake)
        return self._released(), AccelState(lpf, accel)

    def idle(self, s: AccelState) -> tuple[Actuation, AccelState]:
        return self._released(), AccelState()

    def hold(self, s: AccelState) -> tuple[Actuation, AccelState]:
        bar = self.params.modes.standstill_hold_bar
        return self._braking(bar), AccelState(brake=BrakeState(pressure_bar=bar))

    def handover(self, s: AccelState) -> tuple[Actuation, AccelState]:
        bar = max(0.0, s.brake.pressure_bar - self.params.modes.fault_brake_ramp_bar_per_s * self.tick_s)
        act = self._braking(bar) if bar > 0.0 else self._released()
        return act, AccelState(brake=BrakeState(pressure_bar=bar))

    def _braking(self, bar: float) -> Actuation:
        return Actuation(self._v_closed, False, bar, True)

    def _released(self) -> Actuation:
        return Actuation(self._v_closed, False, 0.0, False)
