"""The driver at the HMI: buttons, set speed, time gap and pedals as functions of time.

Buttons are momentary: a press lasts ``PRESS_S`` (scenario.py says why 0.3 s). The ECU
acts on the edge, so the length changes nothing once the press is caught. ``engaged =
true`` in the scenario is a press of Set at t = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vehicle_sim.scenario import PRESS_S, DriverEvent, Scenario, TakeOverParams
from vehicle_sim.vehicle import VehicleParams

BUTTON_SIGNAL = {"set": "SetButton", "resume": "ResumeButton", "cancel": "CancelButton"}


@dataclass(frozen=True)
class Pedals:
    brake: bool
    accel_pct: float


class Driver:
    def __init__(self, sc: Scenario):
        events = list(sc.driver_events)
        if sc.ego.engaged:
            events.insert(0, DriverEvent(0.0, "set"))
        self.events = tuple(events)
        self.set_speed = sc.ego.set_speed_mps
        self.time_gap = sc.ego.time_gap_s

    def _state(self, t_s: float):
        main, set_speed, gap = True, self.set_speed, self.time_gap
        buttons = dict.fromkeys(BUTTON_SIGNAL.values(), 0)
        brake, accel = False, 0.0
        for e in self.events:
            if e.at_s > t_s:
                break
            if e.action in BUTTON_SIGNAL and t_s < e.at_s + PRESS_S:
                buttons[BUTTON_SIGNAL[e.action]] = 1
            elif e.action == "set_speed":
                set_speed = e.value
            elif e.action == "time_gap":
                gap = e.value
            elif e.action == "main_switch":
                main = bool(e.value)
            elif e.action == "brake_pedal" and t_s < e.at_s + e.duration_s:
                brake = True
            elif e.action == "accel_pedal" and t_s < e.at_s + e.duration_s:
                accel = e.value
        return main, set_speed, gap, buttons, brake, accel

    def signals(self, t_s: float) -> dict:
        """DRIVER_INPUTS signals at time t."""
        main, set_speed, gap, buttons, brake, accel = self._state(t_s)
        return {"MainSwitch": int(main), **buttons, "SetSpeedRequest": set_speed, "TimeGapSetting": gap,
                "BrakePedalPressed": int(brake), "AccelPedalPosition": accel}

    def pedals(self, t_s: float) -> Pedals:
        _, _, _, _, brake, accel = self._state(t_s)
        return Pedals(brake, accel)


class TakeOver:
    """A driver who, ``reaction_s`` after ACC became unavailable, brakes as hard as the lead ahead needs.

    Not a full driver model: enough that a fault in a critical moment is judged
    with the driver the standard relies on, not against an empty seat.
    """

    def __init__(self, p: TakeOverParams, vehicle: VehicleParams):
        self.p, self.vehicle = p, vehicle
        self.noticed_s: float | None = None
        self.reason: str | None = None

    def notice(self, t_s: float, reason: str | None) -> None:
        if reason is not None and self.noticed_s is None and self.p.takes_over:
            self.noticed_s, self.reason = t_s, reason

    @property
    def from_s(self) -> float:
        """When the driver's foot is on the brake pedal, if need be (inf: not taken over)."""
        return math.inf if self.noticed_s is None else self.noticed_s + self.p.reaction_s

    def brake_bar(self, gap_m: float, closing_mps: float, v_mps: float) -> float:
        """Pedal pressure once taken over: hold at a stop, brake for the lead when it is near, else none."""
        veh, p = self.vehicle, self.p
        if v_mps < 0.1:
            return veh.driver_brake_bar
        near = math.isfinite(gap_m) and (gap_m < p.time_gap_s * v_mps
                                         or (closing_mps > 0.0 and gap_m < p.ttc_s * closing_mps))
        if not near:
            return 0.0
        need = closing_mps ** 2 / (2.0 * max(gap_m - 2.0, 0.5)) if closing_mps > 0.0 else 0.0
        bar = (need + p.margin_mps2) * veh.mass_kg / veh.brake_force_per_bar_n
        return min(max(bar, veh.driver_brake_bar), veh.brake_pressure_max_bar)
