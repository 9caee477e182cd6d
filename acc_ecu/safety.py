"""The safety layer beyond comfort ACC: forward collision warning and automatic emergency braking.

Both act on time-to-collision with the in-lane target, whether ACC is engaged or
not (as a production AEB does), and only while the inputs are trusted. The
emergency brake asks for far more than the comfort envelope (up to the vehicle's
brake limit) and holds on until the car has stopped, or no longer closes in and
time-to-collision is comfortable again. The driver's accelerator pedal
overrides both braking and warning, as a kick-down does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from acc_ecu.params import SafetyParams


@dataclass(frozen=True, slots=True)
class SafetyState:
    aeb: bool = False
    fcw_left_s: float = 0.0  # the warning stays on at least fcw_hold_s


def ttc_s(gap_m: float, rel_speed_mps: float) -> float:
    """Time-to-collision at constant speeds; infinite when not closing in."""
    return gap_m / -rel_speed_mps if rel_speed_mps < 0.0 else math.inf


def step_safety(gap_m: float | None, rel_speed_mps: float, speed_mps: float, stopped: bool, override: bool,
                p: SafetyParams, tick_s: float, s: SafetyState) -> tuple[bool, bool, SafetyState]:
    """(fcw, aeb, state) for this tick; ``gap_m`` None when there is no target."""
    ttc = math.inf if gap_m is None else ttc_s(gap_m, rel_speed_mps)
    moving = speed_mps > p.min_speed_mps
    if override:
        aeb = False
    elif s.aeb:
        aeb = not (stopped or ttc > p.aeb_release_ttc_s)  # not closing in: ttc is infinite
    else:
        aeb = moving and ttc < p.aeb_ttc_s
    warn = not override and (aeb or (moving and ttc < p.fcw_ttc_s))
    left = p.fcw_hold_s if warn else max(0.0, s.fcw_left_s - tick_s)
    fcw = not override and (warn or left > 0.0)
    return fcw, aeb, SafetyState(aeb, left)
