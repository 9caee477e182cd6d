"""Lower controllers: desired acceleration in, throttle voltage or brake pressure out.

Every lower controller has the same small interface (:class:`LowerController`), so the
stack never knows which actuator is in use or why; exactly one of throttle and brake is
active at any time, by construction.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol


@dataclass(frozen=True, slots=True)
class Actuation:
    throttle_v: float
    throttle_active: bool
    brake_bar: float
    brake_active: bool


class LowerController(Protocol):
    def initial_state(self) -> Any: ...

    def step(self, a_des_mps2: float, speed_mps: float, accel_mps2: float, state: Any,
             emergency: bool = False) -> tuple[Actuation, Any]:
        """Track the desired acceleration for one tick.

        ``emergency``: the automatic emergency brake asks for ``a_des_mps2``; it goes to the
        brake without the comfort low-pass, buffer zone or rate limit, up to the AEB pressure.
        """

    def idle(self, state: Any) -> tuple[Actuation, Any]:
        """Neither actuator (throttle closed, no brake); the controllers start afresh next time."""

    def hold(self, state: Any) -> tuple[Actuation, Any]:
        """Keep the stopped car stopped with the standstill hold pressure."""

    def handover(self, state: Any) -> tuple[Actuation, Any]:
        """After a fault: throttle closed at once, the brake request ramped out from its last value."""

    def coast_decel_mps2(self, speed_mps: float) -> float:
        """The switching line: the car's acceleration with throttle closed and no brake (negative)."""
