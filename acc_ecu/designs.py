"""Upper-controller designs, one per time-gap setting (the design model depends on tau_h).

The default setting is designed when the ECU starts. A setting the driver picks
later is designed on first use: synchronously in SIL, so runs stay deterministic,
or in a background thread on the real-time ECU, because some designs (alqg's
gain table: about 0.65 s) would otherwise stall dozens of ticks. Until the
background design is ready the nearest designed setting keeps control; its
state type is the same, so the hand-over needs nothing special.
"""

from __future__ import annotations

import sys
from concurrent.futures import Future, ThreadPoolExecutor

from acc_ecu import upper
from acc_ecu.params import EcuParams

TIME_GAP_STEP_S = 0.05  # the DBC's TimeGapSetting resolution


class Designs:
    def __init__(self, params: EcuParams, tick_s: float, background: bool = False):
        self.params, self.tick_s = params, tick_s
        self._ready: dict[int, upper.UpperController] = {}
        self._pending: dict[int, Future] = {}
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="design") if background else None
        self.get(params.spacing.default_time_gap_s)  # synchronously: the ECU starts with it
        self._default_key = next(iter(self._ready))

    def _build(self, key: int) -> upper.UpperController:
        return upper.build(self.params, self.tick_s, key * TIME_GAP_STEP_S)

    def get(self, time_gap_s: float) -> upper.UpperController:
        """The controller for this setting, or while it is being designed, the nearest ready one."""
        key = round(time_gap_s / TIME_GAP_STEP_S)
        ctrl = self._ready.get(key)
        if ctrl is not None:
            return ctrl
        if self._pool is None or not self._ready:
            ctrl = self._ready[key] = self._build(key)
            return ctrl
        fut = self._pending.get(key)
        if fut is None:
            fut = self._pending[key] = self._pool.submit(self._build, key)
        if fut.done():
            del self._pending[key]
            try:
                self._ready[key] = fut.result()
            except Exception as e:  # noqa: BLE001 - a failed design must not stop a running ECU
                print(f"warning: no {self.params.controller} design for time gap {key * TIME_GAP_STEP_S:.2f} s "
                      f"({e}); keeping the nearest setting's", file=sys.stderr)
                self._ready[key] = self._nearest(key)
            return self._ready[key]
        return self._nearest(key)

    def _nearest(self, key: int) -> upper.UpperController:
        return self._ready[min(self._ready, key=lambda k: abs(k - key))]

    def wait(self) -> None:
        """Block until every background design has finished (tests, shutdown)."""
        for fut in list(self._pending.values()):
            fut.exception()
