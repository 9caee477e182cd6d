"""Lower controllers: desired acceleration in, throttle voltage or brake pressure out.

One interface, ``step(a_des, speed, accel, hold, state) -> (Actuation, state)``;
the simple feed-forward map here is the first implementation, the fuzzy-PID
throttle and incremental-PID brake replace it behind the same call.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Actuation:
    throttle_v: float
    throttle_active: bool
    brake_bar: float
    brake_active: bool
