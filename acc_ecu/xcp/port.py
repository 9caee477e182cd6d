"""The ECU's XCP slave on its bus, inside the tick loop.

Per tick, the real-time runner hands every XCP command frame it drains to
:meth:`XcpPort.handle` and sends the answers at once; before the stack runs,
:meth:`before_tick` puts a changed calibration into effect (so a write never
lands half-way through a tick); after the outputs are sent, :meth:`after_tick`
fills the measurement RAM and returns the DAQ frames of the tick event.

A change to a table an upper-controller design reads (``designs.DESIGN_TABLES``)
needs a new design, which can take seconds (alqg's gain table): it is made in a
background thread while the ECU runs on, the other tables' changes already in
effect, and swapped in at the first tick boundary after it is done.
"""

from __future__ import annotations

import sys
import threading

import can

from a2l.layout import LAYOUT
from acc_ecu.designs import Designs, needs_design
from acc_ecu.node import EcuNode
from acc_ecu.params import EcuParams
from acc_ecu.xcp.memory import Memory
from acc_ecu.xcp.probe import Probe
from acc_ecu.xcp.slave import XcpSlave

DESIGN_SWITCH_INTERVAL_S = 0.0005  # while a design runs beside the tick, hand the GIL over this often


class _Redesign(threading.Thread):
    def __init__(self, params: EcuParams, tick_s: float):
        super().__init__(name="xcp-redesign", daemon=True)
        self.params, self.tick_s = params, tick_s
        self.designs: Designs | None = None
        self.error: Exception | None = None

    def run(self) -> None:
        try:
            self.designs = Designs(self.params, self.tick_s, all_up_front=True)
        except Exception as e:  # a design that fails (the values are range-checked, but a solver may still give
            self.error = e      # up): the ECU keeps the designs it has, and says so


class XcpPort:
    def __init__(self, node: EcuNode, secret: bytes, cmd_id: int, res_id: int):
        self.node, self.cmd_id, self.res_id = node, cmd_id, res_id
        self.memory = Memory(LAYOUT, node.params)
        self.ticks = 0
        self.slave = XcpSlave(self.memory, secret, node.tick_s, clock_us=self._clock_us)
        self.probe = Probe(LAYOUT, self.memory.meas)
        self._version = self.memory.version
        self._designed = node.params          # the parameter set the running designs were made for
        self._redesign: _Redesign | None = None
        self._failed: EcuParams | None = None  # a set whose design failed: not tried again until it changes
        self._switch_interval = sys.getswitchinterval()
        self.commands = self.errors = self.dropped = 0

    def _clock_us(self) -> int:
        return round(self.ticks * self.node.tick_s * 1e6)

    def send(self, bus: can.BusABC, frames: list[can.Message]) -> None:
        """Send XCP frames; one the bus refuses (a full transmit queue) is dropped and counted: calibration
        traffic never stops the ECU."""
        for frame in frames:
            try:
                bus.send(frame, timeout=0.0)
            except can.CanError:
                self.dropped += 1

    def accepts(self, msg: can.Message) -> bool:
        return msg.arbitration_id == self.cmd_id and not msg.is_extended_id

    def handle(self, msg: can.Message, stamp: float) -> list[can.Message]:
        self.commands += 1
        answers = self.slave.handle(bytes(msg.data))
        self.errors += sum(1 for a in answers if a[0] == 0xFE)
        return [self._frame(a, stamp) for a in answers]

    def _frame(self, payload: bytes, stamp: float) -> can.Message:
        return can.Message(timestamp=stamp, arbitration_id=self.res_id, is_extended_id=False, data=payload)

    def before_tick(self) -> None:
        node, r = self.node, self._redesign
        if r is not None and not r.is_alive():
            self._redesign = None
            sys.setswitchinterval(self._switch_interval)
            if r.designs is None:
                self._failed = r.params
                print(f"error: xcp: the design for the written parameters failed, the ECU keeps its previous "
                      f"design: {r.error}", file=sys.stderr, flush=True)
            elif not needs_design(r.params, node.params):   # made for what the ECU should run on now
                self._designed = node.params
                node.set_params(node.params, r.designs)
            self._design_if_needed()
        if self.memory.version != self._version:
            self._version = self.memory.version
            node.set_params(self.memory.ecu_params())
            self._design_if_needed()

    def _design_if_needed(self) -> None:
        """After a change: start the design the ECU's parameters need, unless one runs (this is asked again when
        it ends) or the same design failed already."""
        params = self.node.params
        if self._redesign is not None:
            return
        if not needs_design(self._designed, params):
            self._designed = params
        elif self._failed is None or needs_design(self._failed, params):
            self._redesign = _Redesign(params, self.node.tick_s)
            sys.setswitchinterval(DESIGN_SWITCH_INTERVAL_S)
            self._redesign.start()

    def after_tick(self, stamp: float) -> list[can.Message]:
        if self.slave.connected:   # nobody can read the measurements otherwise: the tick pays nothing
            self.probe.fill(self.node, self.ticks, self.memory.ecu_page)
        frames = [self._frame(p, stamp) for p in self.slave.event()]   # stamped with this tick's time
        self.ticks += 1
        return frames

    def summary(self) -> dict:
        """For the ECU's statistics: commands answered, errors among the answers, the page it ran on."""
        return {"commands": self.commands, "errors": self.errors, "ecu_page": self.memory.ecu_page,
                "redesigning": self._redesign is not None, "design_failed": self._failed is not None,
                "frames_dropped": self.dropped}
