"""Simple acceleration-to-actuator map: inverse longitudinal model plus an integral trim.

The force the car needs is m * a_des plus the drag and rolling resistance the ECU
expects at this speed; a positive force becomes throttle through the expected
full-throttle force, a negative one brake pressure through the brake gain. The
model is the ECU's estimate, so an integrator on the acceleration error trims what
it gets wrong (mass, grade), frozen while the actuator saturates (anti-windup).
Exactly one actuator is active at a time by construction.
"""

from __future__ import annotations

from dataclasses import dataclass

from acc_ecu.lower import Actuation
from acc_ecu.params import G_MPS2, LowerParams

@dataclass(frozen=True, slots=True)
class MapState:
    correction_mps2: float = 0.0


class SimpleMap:
    """A :class:`~acc_ecu.lower.LowerController`."""

    def __init__(self, p: LowerParams, tick_s: float):
        self.p, self.tick_s = p, tick_s
        self._drag = 0.5 * p.air_density_kgpm3 * p.cda_m2
        self.v_closed = p.throttle_v_closed

    def initial_state(self) -> MapState:
        return MapState()

    def idle(self) -> Actuation:
        return Actuation(self.v_closed, False, 0.0, False)

    def hold(self) -> Actuation:
        return Actuation(self.v_closed, False, self.p.standstill_hold_bar, True)

    def step(self, a_des: float, speed_mps: float, accel_mps2: float, state: MapState) -> tuple[Actuation, MapState]:
        p = self.p
        a_cmd = a_des + state.correction_mps2
        resist = self._drag * speed_mps * speed_mps + (p.rolling_coeff * p.mass_kg * G_MPS2 if speed_mps > 0.05 else 0.0)
        force = p.mass_kg * a_cmd + resist
        saturated = False
        if force >= 0.0:
            f_max = min(p.drive_force_max_n, p.drive_power_max_w / max(speed_mps, 1.0))
            frac = force / f_max
            if frac > 1.0:
                frac, saturated = 1.0, True
            volts = p.throttle_v_closed + frac * (p.throttle_v_open - p.throttle_v_closed)
            out = Actuation(volts, True, 0.0, False)
        else:
            bar = -force / p.brake_force_per_bar_n
            if bar > p.brake_pressure_max_bar:
                bar, saturated = p.brake_pressure_max_bar, True
            out = Actuation(self.v_closed, False, bar, True)
        corr = state.correction_mps2
        if not saturated and speed_mps > p.standstill_speed_mps:
            corr += p.ki_accel_per_s * (a_des - accel_mps2) * self.tick_s
            corr = max(-p.correction_max_mps2, min(p.correction_max_mps2, corr))
        return out, MapState(corr)
