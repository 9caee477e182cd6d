"""Lower controllers: desired acceleration in, throttle voltage or brake pressure out.

Every lower controller has the same small interface (:class:`LowerController`);
the simple feed-forward map is the first one, the fuzzy-PID throttle and the
incremental-PID brake replace it behind the same calls.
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

    def step(self, a_des_mps2: float, speed_mps: float, accel_mps2: float, state: Any) -> tuple[Actuation, Any]:
        """Track the desired acceleration for one tick."""

    def idle(self) -> Actuation:
        """Neither actuator: throttle closed, no brake request."""

    def hold(self) -> Actuation:
        """Keep the stopped car stopped."""
