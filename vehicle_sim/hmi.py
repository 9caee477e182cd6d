"""The driver's display: ACC_STATUS, supervised like any input, and when to tell the driver to take over.

ACC is *unavailable* to the driver when the ECU asks for a take-over, when
ACC_STATUS is lost or invalid after it had been there, or when the actuator
interface fell back to idle (a chime and a message in a real car). The driver
model reacts to that (:class:`vehicle_sim.driver.TakeOver`).
"""

from __future__ import annotations

from dbc import Decoded, Network
from dbc.e2e import InputMonitor, SupervisionParams, Validity


class Hmi:
    def __init__(self, network: Network, params: SupervisionParams):
        self.monitor = InputMonitor("ACC_STATUS", network.cycle_time_s("ACC_STATUS"), params)
        self._shown = False  # ACC_STATUS has been on the display at least once

    def receive(self, dec: Decoded, now_s: float) -> None:
        self.monitor.on_frame(dec, now_s)

    def unavailable(self, sup_s: float, actuator_fallback: bool) -> str | None:
        """Why the driver is told ACC is unavailable at supervision time ``sup_s``, or None."""
        validity, reason = self.monitor.evaluate(sup_s)
        if validity in (Validity.VALID, Validity.DEGRADED):
            self._shown = True
            if self.monitor.value["TakeOverRequest"]:
                return "take-over request"
        elif self._shown:
            return f"ACC_STATUS {reason.value}"
        if actuator_fallback:
            return "actuator fallback"
        return None
