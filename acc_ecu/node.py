"""The ECU as a node on the bus, without a clock: frames in, one tick, frames out.

:class:`EcuNode` owns the E2E receiver and transmitter, the latest value of every
input frame with its receive time, and the transmit schedule of the output frames
at their DBC cycle times. The real-time runner and the SIL loop both drive it;
only they know what time it is.
"""

from __future__ import annotations

import can

from acc_ecu.params import EcuParams
from acc_ecu.signals import (CameraObject, DriverInputs, EcuInputs, EcuOutputs, FaultReason, FaultSource,
                             RadarObject)
from acc_ecu.stack import AccStack
from dbc import E2EStatus, Network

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
# An input that went stale while its frames kept coming but failed E2E is reported as that failure.
_STALE_BECAUSE = {E2EStatus.CRC_ERROR: FaultReason.E2E_CRC, E2EStatus.COUNTER_REPEATED: FaultReason.E2E_COUNTER}
NODE = "ACC_ECU"


class EcuNode:
    def __init__(self, network: Network, params: EcuParams, tick_s: float, design_all_up_front: bool = False):
        self.network, self.params, self.tick_s = network, params, tick_s
        self.rx = network.receiver()
        self.tx = network.transmitter(NODE)
        self.stack = AccStack(params, tick_s, design_all_up_front)
        self.state = self.stack.initial_state()
        self.latest: dict[str, tuple[dict, float]] = {}
        self.last_status: dict[str, E2EStatus] = {}
        self.age_limit_s = {n: params.timeouts.stale_cycles * network.cycle_time_s(n) for n in INPUT_SOURCES}
        self.cycle_s = {n: network.cycle_time_s(n) for n in OUTPUT_FRAMES}
        self.next_due_s: dict[str, float] | None = None
        self.last_outputs: EcuOutputs | None = None

    def receive(self, msg: can.Message, now_s: float) -> None:
        """Take one frame. A CRC failure or a repeated counter (a frozen sender) does not refresh
        the input, so such an input goes stale and the fault names why; lost frames are tolerated."""
        dec = self.rx.decode(msg)
        if dec is None or dec.name not in INPUT_SOURCES:
            return
        self.last_status[dec.name] = dec.status
        if dec.status is E2EStatus.OK or dec.status is E2EStatus.COUNTER_SKIPPED:
            self.latest[dec.name] = (dec.signals, now_s)

    def _supervise(self, now_s: float) -> tuple[FaultReason, FaultSource]:
        for name, source in INPUT_SOURCES.items():
            got = self.latest.get(name)
            if got is None:
                return FaultReason.INPUT_MISSING, source
            if now_s - got[1] > self.age_limit_s[name]:
                return _STALE_BECAUSE.get(self.last_status.get(name), FaultReason.INPUT_STALE), source
        return FaultReason.NONE, FaultSource.NONE

    def inputs(self, now_s: float) -> EcuInputs:
        """This tick's inputs from the latest frames, with supervision of their age."""
        fault, source = self._supervise(now_s)
        if fault is not FaultReason.NONE:
            vs = self.latest.get("VEHICLE_STATE", ({}, 0.0))[0]
            drv = self.latest.get("DRIVER_INPUTS", ({}, 0.0))[0]
            return EcuInputs(vs.get("EgoSpeed", 0.0), vs.get("LongAccel", 0.0), _driver(drv) if drv else DriverInputs(),
                             (), (), fault, source)
        vs = self.latest["VEHICLE_STATE"][0]
        radar = []
        for n in RADAR_FRAMES:
            s = self.latest[n][0]
            if s["Valid"]:
                radar.append(RadarObject(s["Range"], s["RangeRate"], s["LateralOffset"], int(s["ObjectID"])))
        camera = []
        for n in CAMERA_FRAMES:
            s = self.latest[n][0]
            if s["Valid"]:
                camera.append(CameraObject(s["Distance"], s["RelSpeed"], int(s["Lane"]), s["Confidence"],
                                           int(s["ObjectID"])))
        return EcuInputs(vs["EgoSpeed"], vs["LongAccel"], _driver(self.latest["DRIVER_INPUTS"][0]),
                         tuple(radar), tuple(camera))

    def tick(self, now_s: float, stamp: float = 0.0) -> list[can.Message]:
        """Run the stack once; return the output frames due at ``now_s`` (timestamped ``stamp``)."""
        out, self.state = self.stack.step(self.inputs(now_s), self.state)
        self.last_outputs = out
        if self.next_due_s is None:
            self.next_due_s = dict.fromkeys(OUTPUT_FRAMES, now_s)
        frames = []
        eps = 1e-3 * self.tick_s
        for name in OUTPUT_FRAMES:
            due = self.next_due_s[name]
            if now_s + eps >= due:
                frames.append(self.tx.encode(name, _signals(name, out), stamp))
                cycle = self.cycle_s[name]
                due += cycle
                self.next_due_s[name] = due if due > now_s else now_s + cycle  # after an overrun, no burst
        return frames


def _driver(s: dict) -> DriverInputs:
    return DriverInputs(bool(s["MainSwitch"]), bool(s["SetButton"]), bool(s["ResumeButton"]),
                        bool(s["CancelButton"]), s["SetSpeedRequest"], s["TimeGapSetting"],
                        bool(s["BrakePedalPressed"]), s["AccelPedalPosition"])


def _signals(name: str, o: EcuOutputs) -> dict[str, float]:
    if name == "ACC_THROTTLE":
        return {"ThrottleActive": int(o.throttle_active), "ThrottleVoltage": o.throttle_v}
    if name == "ACC_BRAKE":
        return {"BrakeActive": int(o.brake_active), "EmergencyBrake": int(o.emergency_brake), "BrakePressure": o.brake_bar}
    return {"Mode": int(o.mode), "TargetDetected": int(o.target_detected), "SetSpeed": o.set_speed_mps,
            "TimeGap": o.time_gap_s, "FaultReason": int(o.fault), "FCW": int(o.fcw), "TakeOverRequest": int(o.take_over_request),
            "AccelRequest": o.accel_request_mps2, "DesiredGap": o.desired_gap_m,
            "FaultSource": int(o.fault_source)}
