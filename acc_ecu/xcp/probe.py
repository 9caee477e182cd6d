"""Fills the measurement RAM from the node after each tick: what DAQ and polling read.

One getter per measurement of :data:`a2l.layout.LAYOUT`; a measurement declared
there without a getter here fails at start-up, not silently at 0.
"""

from __future__ import annotations

import struct
from typing import Callable

from a2l.layout import MEAS_BASE, Layout
from acc_ecu.node import EcuNode
from dbc.e2e import Check

_Getter = Callable[[EcuNode], float | int]


def _gain(node: EcuNode, gain: str) -> float:
    lower = node.state.lower
    return getattr(lower.throttle, gain) if lower is not None else 0.0


def _d_err(node: EcuNode) -> float:
    o = node.last_outputs
    return o.desired_gap_m - o.gap_m if o.target_detected else 0.0


GETTERS: dict[str, _Getter] = {
    "mode": lambda n: int(n.last_outputs.mode),
    "target_detected": lambda n: int(n.last_outputs.target_detected),
    "target_id": lambda n: -1 if n.state.target_id is None else n.state.target_id,
    "speed_mps": lambda n: n.last_inputs.speed_mps,
    "accel_mps2": lambda n: n.last_inputs.accel_mps2,
    "set_speed_mps": lambda n: n.last_outputs.set_speed_mps,
    "time_gap_s": lambda n: n.last_outputs.time_gap_s,
    "gap_m": lambda n: n.last_outputs.gap_m,
    "desired_gap_m": lambda n: n.last_outputs.desired_gap_m,
    "l_desire_m": lambda n: n.params.switching.t_safety * n.last_outputs.desired_gap_m,
    "d_err_m": _d_err,
    "v_rel_mps": lambda n: n.last_outputs.rel_speed_mps,
    "a_des_mps2": lambda n: n.state.a_des_mps2,
    "accel_request_mps2": lambda n: n.last_outputs.accel_request_mps2,
    "throttle_v": lambda n: n.last_outputs.throttle_v,
    "throttle_active": lambda n: int(n.last_outputs.throttle_active),
    "brake_bar": lambda n: n.last_outputs.brake_bar,
    "brake_active": lambda n: int(n.last_outputs.brake_active),
    "fuzzy_kp": lambda n: _gain(n, "kp_pct_per_mps2"),
    "fuzzy_ki": lambda n: _gain(n, "ki_pct_per_mps2s"),
    "fcw": lambda n: int(n.last_outputs.fcw),
    "aeb": lambda n: int(n.last_outputs.emergency_brake),
    "fault_reason": lambda n: int(n.last_outputs.fault),
    "fault_source": lambda n: int(n.last_outputs.fault_source),
    "e2e_errors": lambda n: sum(k for m in n.monitors.values() for c, k in m.counts.items()
                                if c is not Check.OK and c is not Check.OK_SOME_LOST),
}
_OWN = ("tick", "ecu_page")   # filled by the port, which knows them


class Probe:
    def __init__(self, layout: Layout, meas: bytearray):
        self.meas = meas
        self._fields: list[tuple[int, struct.Struct, _Getter]] = []
        self._own: dict[str, tuple[int, struct.Struct]] = {}
        for m in layout.measurements:
            packer = struct.Struct({"f32": "<f", "i32": "<i", "u32": "<I", "u8": "<B"}[m.kind])
            if m.name in _OWN:
                self._own[m.name] = (m.address - MEAS_BASE, packer)
            elif m.name in GETTERS:
                self._fields.append((m.address - MEAS_BASE, packer, GETTERS[m.name]))
            else:  # pragma: no cover - a declaration error
                raise KeyError(f"measurement '{m.name}' has no getter in acc_ecu/xcp/probe.py")

    def fill(self, node: EcuNode, tick: int, ecu_page: int) -> None:
        meas = self.meas
        for off, packer, get in self._fields:
            packer.pack_into(meas, off, get(node))
        off, packer = self._own["tick"]
        packer.pack_into(meas, off, tick & 0xFFFF_FFFF)
        off, packer = self._own["ecu_page"]
        packer.pack_into(meas, off, ecu_page)
