"""The ECU as a node on the bus, without a clock: frames in, one tick, frames out.

:class:`EcuNode` owns the supervision of every input frame (:class:`dbc.e2e.InputMonitor`:
E2E sequence, timeouts, degradation), the plausibility cross-checks, the watch on
its own frame ids, the transmitter and the transmit schedule of the output frames
at their DBC cycle times. The real-time runner and the SIL loop both drive it;
only they know what time it is.

``now_s`` is the ECU's *supervision clock*: the time the ECU itself has run. The
real-time runner passes the number of ticks it has executed times the tick, so
a stall of the ECU (its own overrun, or the whole machine held up for tens of
milliseconds, as a shared VM or a PC without a real-time kernel does) does not
age its inputs: an input that is old only because the ECU could not look is
not its sender's fault. A sender that stops is still found after the same
number of ECU ticks as always. SIL passes simulated time, which is the same.
"""

from __future__ import annotations

import collections
import dataclasses
from dataclasses import dataclass

import can

from acc_ecu.params import EcuParams
from acc_ecu.plausibility import ObjectSample, Observed, PlausibilityState, step_plausibility
from acc_ecu.signals import (CameraObject, DriverInputs, EcuInputs, EcuOutputs, FaultReason, FaultSource,
                             RadarObject)
from acc_ecu.stack import AccStack
from dbc import Network
from dbc.e2e import InputMonitor, Reason, Validity

RADAR_FRAMES = ("RADAR_OBJ_1", "RADAR_OBJ_2", "RADAR_OBJ_3", "RADAR_OBJ_4")
CAMERA_FRAMES = ("CAMERA_OBJ_1", "CAMERA_OBJ_2")
INPUT_SOURCES: dict[str, FaultSource] = {
    "VEHICLE_STATE": FaultSource.VEHICLE_STATE,
    "WHEEL_SPEEDS": FaultSource.WHEEL_SPEEDS,
    "DRIVER_INPUTS": FaultSource.DRIVER,
    **{n: FaultSource.RADAR for n in RADAR_FRAMES},
    **{n: FaultSource.CAMERA for n in CAMERA_FRAMES},
}
OUTPUT_FRAMES = ("ACC_THROTTLE", "ACC_BRAKE", "ACC_STATUS")
_FAULT_OF = {Reason.MISSING: FaultReason.INPUT_MISSING, Reason.TIMEOUT: FaultReason.INPUT_STALE,
             Reason.LATE: FaultReason.INPUT_STALE, Reason.CRC: FaultReason.E2E_CRC,
             Reason.REPEATED: FaultReason.E2E_REPEATED, Reason.SEQUENCE: FaultReason.E2E_SEQUENCE,
             Reason.RANGE: FaultReason.OUT_OF_RANGE}
_USABLE = (Validity.VALID, Validity.DEGRADED)
WHEELS = ("WheelSpeedFL", "WheelSpeedFR", "WheelSpeedRL", "WheelSpeedRR")
NODE = "ACC_ECU"


@dataclass(frozen=True, slots=True)
class Verdict:
    """The supervision's verdict at ``t_s``: a fault (ECU to FAULT) or a degraded input, or neither."""

    t_s: float
    fault: FaultReason
    source: FaultSource
    degraded: FaultSource = FaultSource.NONE


class EcuNode:
    def __init__(self, network: Network, params: EcuParams, tick_s: float, design_all_up_front: bool = False):
        self.network, self.params, self.tick_s = network, params, tick_s
        self.tx = network.transmitter(NODE)
        self.stack = AccStack(params, tick_s, design_all_up_front)
        self.state = self.stack.initial_state()
        self.monitors = {n: InputMonitor(n, network.cycle_time_s(n), params.supervision) for n in INPUT_SOURCES}
        self._own_ids = frozenset(network.frame_id(n) for n in OUTPUT_FRAMES)
        self._conflicts_s: collections.deque[float] = collections.deque()
        self.id_conflicts = 0
        self._plausibility = PlausibilityState()
        self._seen_s: dict[str, float | None] = dict.fromkeys(RADAR_FRAMES + CAMERA_FRAMES)
        self.verdict = Verdict(0.0, FaultReason.INPUT_MISSING, FaultSource.VEHICLE_STATE)
        self.verdicts: list[Verdict] = []  # every change, for the run's record
        self.cycle_s = {n: network.cycle_time_s(n) for n in OUTPUT_FRAMES}
        self.next_due_s: dict[str, float] | None = None
        self.last_outputs: EcuOutputs | None = None
        self.last_inputs: EcuInputs | None = None

    def set_params(self, params: EcuParams, designs=None) -> None:
        """Run on ``params`` from the next tick (see :meth:`AccStack.set_params`); supervision keeps what it saw."""
        if params.supervision != self.params.supervision:
            for m in self.monitors.values():
                m.retune(params.supervision)
        self.params = params
        self.stack.set_params(params, designs)
        if designs is not None:  # the upper controller restarts on its new design
            self.state = dataclasses.replace(self.state, design_level=None)

    def receive(self, msg: can.Message, now_s: float) -> None:
        """Take one frame: an input goes to its monitor; one of our own ids from someone else is an id conflict."""
        if msg.arbitration_id in self._own_ids and not msg.is_extended_id:
            self._conflicts_s.append(now_s)  # never our own: a bus does not echo a node's frames to it
            self.id_conflicts += 1
            return
        dec = self.network.decode(msg)
        if dec is None:
            return
        monitor = self.monitors.get(dec.name)
        if monitor is not None:
            monitor.on_frame(dec, now_s)

    def _value(self, name: str) -> dict | None:
        m = self.monitors[name]
        return m.value if m.validity in _USABLE else None

    def _observed(self) -> Observed:
        vs, ws, drv = self._value("VEHICLE_STATE"), self._value("WHEEL_SPEEDS"), self._value("DRIVER_INPUTS")
        o = self.last_outputs
        objects = {}
        for names, rate, report in ((RADAR_FRAMES, "RangeRate", ("Range", "RangeRate", "LateralOffset")),
                                    (CAMERA_FRAMES, "RelSpeed", ("Distance", "RelSpeed", "Confidence"))):
            samples = []
            for slot, name in enumerate(names):
                m = self.monitors[name]
                if m.value_t_s != self._seen_s[name] and m.validity in _USABLE:
                    self._seen_s[name] = m.value_t_s
                    s = m.value
                    samples.append(ObjectSample(slot=slot, valid=bool(s["Valid"]), object_id=int(s["ObjectID"]),
                                                rate_mps=s[rate], report=tuple(s[k] for k in report)))
            objects[rate] = tuple(samples)
        return Observed(speed_mps=None if vs is None else vs["EgoSpeed"],
                        wheel_speeds_mps=None if ws is None else tuple(ws[k] for k in WHEELS),
                        brake_actual_bar=None if vs is None else vs["BrakePressureActual"],
                        brake_pedal=bool(drv and drv["BrakePedalPressed"]),
                        brake_request_bar=o.brake_bar if o is not None and o.brake_active else 0.0,
                        radar=objects["RangeRate"], camera=objects["RelSpeed"])

    def supervise(self, now_s: float) -> Verdict:
        """Judge every input at ``now_s``: the first missing or invalid one in network order faults the ECU,
        then an id conflict, then plausibility; otherwise the first degraded one is reported."""
        fault, source, degraded = FaultReason.NONE, FaultSource.NONE, FaultSource.NONE
        for name, src in INPUT_SOURCES.items():
            validity, reason = self.monitors[name].evaluate(now_s)
            if validity in (Validity.MISSING, Validity.INVALID):
                if fault is FaultReason.NONE:
                    fault, source = _FAULT_OF[reason], src
            elif validity is Validity.DEGRADED and degraded is FaultSource.NONE:
                degraded = src
        pp = self.params.plausibility
        conflicts = self._conflicts_s
        while conflicts and conflicts[0] < now_s - pp.id_conflict_window_s:
            conflicts.popleft()
        if fault is FaultReason.NONE and len(conflicts) >= pp.id_conflict_frames:
            fault, source = FaultReason.ID_CONFLICT, FaultSource.OWN_FRAMES
        implausible, self._plausibility = step_plausibility(self._observed(), self._plausibility, pp, self.tick_s)
        if fault is FaultReason.NONE and implausible is not FaultSource.NONE:
            fault, source = FaultReason.IMPLAUSIBLE, implausible
        v = self.verdict
        if (fault, source, degraded) != (v.fault, v.source, v.degraded) or not self.verdicts:
            self.verdict = Verdict(now_s, fault, source, degraded)
            self.verdicts.append(self.verdict)
        return self.verdict

    def inputs(self, now_s: float) -> EcuInputs:
        """This tick's inputs: the monitors' last good values (held while degraded), with the verdict."""
        v = self.supervise(now_s)
        vs, drv = self.monitors["VEHICLE_STATE"].value or {}, self.monitors["DRIVER_INPUTS"].value
        driver = _driver(drv) if drv else DriverInputs()
        if v.fault is not FaultReason.NONE:
            return EcuInputs(vs.get("EgoSpeed", 0.0), vs.get("LongAccel", 0.0), driver, (), (), v.fault, v.source)
        radar = tuple(radar_object(s) for n in RADAR_FRAMES if (s := self.monitors[n].value)["Valid"])
        camera = tuple(camera_object(s) for n in CAMERA_FRAMES if (s := self.monitors[n].value)["Valid"])
        return EcuInputs(vs["EgoSpeed"], vs["LongAccel"], driver, radar, camera)

    def tick(self, now_s: float, stamp: float = 0.0) -> list[can.Message]:
        """Run the stack once; return the output frames due at ``now_s`` (timestamped ``stamp``)."""
        self.last_inputs = self.inputs(now_s)
        out, self.state = self.stack.step(self.last_inputs, self.state)
        self.last_outputs = out
        if self.next_due_s is None:
            self.next_due_s = dict.fromkeys(OUTPUT_FRAMES, now_s)
        frames = []
        eps = 1e-3 * self.tick_s
        degraded = self.verdict.degraded
        for name in OUTPUT_FRAMES:
            due = self.next_due_s[name]
            if now_s + eps >= due:
                frames.append(self.tx.encode(name, _signals(name, out, degraded), stamp))
                cycle = self.cycle_s[name]
                due += cycle
                self.next_due_s[name] = due if due > now_s else now_s + cycle  # after an overrun, no burst
        return frames

    def supervision_summary(self) -> dict:
        """What the supervision saw, for the run's record: E2E checks per input, id conflicts, verdict changes."""
        return {"checks": {n: m.checks_json() for n, m in self.monitors.items()},
                "id_conflicts": self.id_conflicts,
                "verdicts": [{"t_s": v.t_s, "fault": v.fault.name, "source": v.source.name,
                              "degraded": v.degraded.name} for v in self.verdicts[-1000:]]}


def radar_object(s: dict) -> RadarObject:
    """A RADAR_OBJ_n frame's signals as the object the stack takes."""
    return RadarObject(s["Range"], s["RangeRate"], s["LateralOffset"], int(s["ObjectID"]))


def camera_object(s: dict) -> CameraObject:
    """A CAMERA_OBJ_n frame's signals as the object the stack takes."""
    return CameraObject(s["Distance"], s["RelSpeed"], int(s["Lane"]), s["Confidence"], int(s["ObjectID"]))


def _driver(s: dict) -> DriverInputs:
    return DriverInputs(bool(s["MainSwitch"]), bool(s["SetButton"]), bool(s["ResumeButton"]),
                        bool(s["CancelButton"]), s["SetSpeedRequest"], s["TimeGapSetting"],
                        bool(s["BrakePedalPressed"]), s["AccelPedalPosition"])


def _signals(name: str, o: EcuOutputs, degraded: FaultSource) -> dict[str, float]:
    if name == "ACC_THROTTLE":
        return {"ThrottleActive": int(o.throttle_active), "ThrottleVoltage": o.throttle_v}
    if name == "ACC_BRAKE":
        return {"BrakeActive": int(o.brake_active), "EmergencyBrake": int(o.emergency_brake), "BrakePressure": o.brake_bar}
    shown = o.fault_source if o.fault is not FaultReason.NONE else degraded
    return {"Mode": int(o.mode), "TargetDetected": int(o.target_detected), "SetSpeed": o.set_speed_mps,
            "TimeGap": o.time_gap_s, "FaultReason": int(o.fault), "FCW": int(o.fcw), "TakeOverRequest": int(o.take_over_request),
            "AccelRequest": o.accel_request_mps2, "DesiredGap": o.desired_gap_m,
            "FaultSource": int(shown), "InputDegraded": int(degraded is not FaultSource.NONE)}
