"""Upper-controller designs, one per design level of the time gap (the design model depends on tau_h).

The driver's time gap is used as set for the desired gap (eq. 8); the design
model takes the nearest design level (a multiple of ``design_time_gap_step_s``),
as production ACC offers a few distance settings. A design can take long (alqg's
gain table: about 0.65 s), so the real-time ECU designs every level before its
first tick and never inside one; SIL designs a level on first use (same levels,
same results, less start-up).
"""

from __future__ import annotations

from acc_ecu import upper
from acc_ecu.params import EcuParams

# The parameter tables an upper-controller design reads (tests/test_xcp.py checks acc_ecu/upper against it):
# a change to one of them needs a new design, a change elsewhere only the next tick.
DESIGN_TABLES = ("controller", "spacing", "plant", "lqr", "pid", "lqg", "alqg", "mpc", "qlearn", "robust", "limits")


def needs_design(old: EcuParams, new: EcuParams) -> bool:
    return any(getattr(old, t) != getattr(new, t) for t in DESIGN_TABLES)


class Designs:
    def __init__(self, params: EcuParams, tick_s: float, all_up_front: bool = False):
        self.params, self.tick_s = params, tick_s
        sp = params.spacing
        self.step_s = sp.design_time_gap_step_s
        self._lo = round(sp.time_gap_min_s / self.step_s)
        self._hi = round(sp.time_gap_max_s / self.step_s)
        self._ready: dict[int, upper.UpperController] = {}
        for level in (range(self._lo, self._hi + 1) if all_up_front else (self.level(sp.default_time_gap_s),)):
            self._get(level)

    def level(self, time_gap_s: float) -> int:
        """The design level for this time gap (an integer, in steps)."""
        return min(self._hi, max(self._lo, round(time_gap_s / self.step_s)))

    def _get(self, level: int) -> upper.UpperController:
        ctrl = self._ready.get(level)
        if ctrl is None:
            ctrl = self._ready[level] = upper.build(self.params, self.tick_s, level * self.step_s)
        return ctrl

    def get(self, time_gap_s: float) -> tuple[int, upper.UpperController]:
        """(level, controller) for this time gap."""
        level = self.level(time_gap_s)
        return level, self._get(level)
