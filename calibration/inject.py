"""Fault insertion between the nodes and the bus, as a HIL rig's fault box does, deterministically.

A :class:`FaultSpec` names a fault on one frame id (or the ECU's or the sensors'
frames as a whole, or the bus) and when it acts; :class:`Injector` applies a set
of them to the frames the SIL loop puts on the bus (:class:`calibration.sil.Injector`).
Frames are altered with the network's own codec where the fault keeps E2E
intact (frozen data, out of range: the CRC is recomputed, as a faulty sender
would compute it), and left corrupt where it does not (bad CRC).

Kinds (:data:`vehicle_sim.scenario.FAULT_KINDS`; ``at_s`` starts them, windowed ones last ``duration_s``):

- ``drop-one``, ``drop-burst`` (``frames`` frames), ``lost`` (for good);
- ``delay``: every frame held back by ``delay_cycles`` of its cycle, in order,
  as a store-and-forward gateway would;
- ``bad-crc``; ``frozen`` (the same frame again: counter and data stand still);
  ``frozen-data`` (counter moving, data frozen); ``out-of-range`` (one signal
  beyond its DBC range, E2E intact);
- ``second-sender``: another node sends the id too, with its own counter and
  its own content, half a cycle out of phase;
- ``babble``: a node floods id ``babble_id`` (0x001, above every id of ours) far
  beyond what the bus carries;
- ``ecu-silent``, ``sensors-silent``: the ECU's frames, or every radar and camera
  frame, stop for good.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import can

from dbc import Network
from vehicle_sim.scenario import FaultSpec

SENSOR_FRAMES = ("RADAR_OBJ_1", "RADAR_OBJ_2", "RADAR_OBJ_3", "RADAR_OBJ_4", "CAMERA_OBJ_1", "CAMERA_OBJ_2")
ECU_FRAMES = ("ACC_THROTTLE", "ACC_BRAKE", "ACC_STATUS")
BABBLE_PERIOD_S = 1e-4  # 10,000 frames/s: 2.7 times what 500 kbit/s carries

# What a second sender on an id says: plausible frames that would mislead if used (a phantom car close
# ahead, a cancel, full throttle, 150 bar of brake: the probe).
SPOOF = {
    "VEHICLE_STATE": {"EgoSpeed": 3.0},
    "WHEEL_SPEEDS": {"WheelSpeedFL": 3.0, "WheelSpeedFR": 3.0, "WheelSpeedRL": 3.0, "WheelSpeedRR": 3.0},
    "DRIVER_INPUTS": {"MainSwitch": 1, "CancelButton": 1, "TimeGapSetting": 1.5},
    **{n: {"Valid": 1, "ObjectID": 9, "Range": 8.0, "RangeRate": -5.0, "Measured": 1}
       for n in SENSOR_FRAMES[:4]},
    **{n: {"Valid": 1, "ObjectID": 9, "Distance": 8.0, "RelSpeed": -5.0, "Lane": 1, "Confidence": 95, "Class": 1}
       for n in SENSOR_FRAMES[4:]},
    "ACC_THROTTLE": {"ThrottleActive": 1, "ThrottleVoltage": 4.5},
    "ACC_BRAKE": {"BrakeActive": 1, "EmergencyBrake": 1, "BrakePressure": 150.0},
    "ACC_STATUS": {"Mode": 0},
}


@dataclass
class _State:
    seen: int = 0                       # frames of the id since the fault began
    first: can.Message | None = None    # the frame the data (or all) is frozen at
    last_release_s: float = -math.inf   # delay: frames leave in order
    originals: list[tuple[float, can.Message]] = field(default_factory=list)  # frozen-data: what was sent
    held: list[tuple[float, can.Message, str]] = field(default_factory=list)  # (release, frame, its sender)


class Injector:
    """Applies ``specs`` to the frames each node sends (see :class:`calibration.sil.Injector`)."""

    def __init__(self, network: Network, specs: tuple[FaultSpec, ...]):
        self.network, self.specs = network, specs
        self._names = {network.frame_id(n): n for n in network.names}
        self._state = {s: _State() for s in specs}
        self._spoofer = network.transmitter()
        self._next_babble = {s: s.at_s for s in specs if s.kind == "babble"}

    def originals(self, spec: FaultSpec) -> list[tuple[float, can.Message]]:
        """For frozen data: the frames the sender really sent meanwhile (the first is the frozen one)."""
        return self._state[spec].originals

    def _applies(self, spec: FaultSpec, name: str | None) -> bool:
        if spec.kind == "ecu-silent":
            return name in ECU_FRAMES
        if spec.kind == "sensors-silent":
            return name in SENSOR_FRAMES
        return spec.frame == name

    def process(self, frames: list[can.Message], source: str, t_from_s: float,
                t_to_s: float) -> list[tuple[float, can.Message, str]]:
        out: list[tuple[float, can.Message, str]] = []
        for m in frames:
            name = self._names.get(m.arbitration_id)
            t = m.timestamp
            item: tuple[float, can.Message, str] | None = (t, m, source)
            for spec in self.specs:
                if item is None or not self._applies(spec, name):
                    continue
                if spec.at_s <= t < spec.end_s:
                    item = self._apply(spec, item)
                elif spec.kind == "delay" and t >= spec.end_s and self._state[spec].last_release_s > t:
                    item = self._queue_behind(spec, item)  # after the window: no overtaking the delayed
            if item is not None:
                out.append(item)
        for spec in self.specs:  # frames held back, and other senders' frames, due in this window
            state = self._state[spec]
            while state.held and state.held[0][0] <= t_to_s:
                out.append(state.held.pop(0))
            if spec.kind == "babble" and source == "sim":
                out += self._babble(spec, t_from_s, t_to_s)
        out.sort(key=lambda x: x[0])
        return out

    def _apply(self, spec: FaultSpec, item: tuple[float, can.Message, str]) -> tuple[float, can.Message, str] | None:
        t, m, source = item
        state = self._state[spec]
        state.seen += 1
        kind, net = spec.kind, self.network
        if kind in ("lost", "ecu-silent", "sensors-silent") or (kind == "drop-one" and state.seen == 1) \
                or (kind == "drop-burst" and state.seen <= spec.frames):
            return None
        if kind in ("drop-one", "drop-burst"):
            return item
        name = spec.frame
        if kind == "delay":
            release = max(t + spec.delay_cycles * net.cycle_time_s(name), state.last_release_s)
            state.last_release_s = release
            state.held.append((release, m, source))
            return None
        if kind == "bad-crc":
            return t, _with(m, bytes([m.data[0] ^ 0xFF]) + bytes(m.data[1:])), source
        if kind == "frozen":
            state.first = state.first or m
            return t, _with(state.first, bytes(state.first.data)), source
        if kind == "frozen-data":
            state.originals.append((t, m))
            state.first = state.first or m
            data = bytearray(state.first.data)
            data[1] = (data[1] & 0xF0) | (m.data[1] & 0x0F)  # the sender's live counter
            data[0] = net.crc(bytes(data[1:]), name)
            return t, _with(m, bytes(data)), source
        if kind == "out-of-range":
            return t, _with(m, _beyond_range(net, name, m)), source
        # second-sender: the live frame passes; another node's follows half a cycle later
        spoof = self._spoofer.encode(name, SPOOF[name])
        spoof.timestamp = t + 0.5 * net.cycle_time_s(name)
        state.held.append((spoof.timestamp, spoof, "other"))
        return item

    def _queue_behind(self, spec: FaultSpec, item: tuple[float, can.Message, str]) -> None:
        """A frame after the delay window waits behind the ones still held: a gateway does not reorder."""
        state = self._state[spec]
        state.held.append((state.last_release_s, item[1], item[2]))
        return None

    def _babble(self, spec: FaultSpec, t_from_s: float, t_to_s: float) -> list[tuple[float, can.Message, str]]:
        out = []
        t = self._next_babble[spec]
        while t <= t_to_s and t < spec.end_s:
            if t > t_from_s:
                out.append((t, can.Message(timestamp=t, arbitration_id=spec.babble_id, data=bytes(8),
                                           is_extended_id=False), "other"))
            t += BABBLE_PERIOD_S
        self._next_babble[spec] = t
        return out


def _with(m: can.Message, data: bytes) -> can.Message:
    return can.Message(timestamp=m.timestamp, arbitration_id=m.arbitration_id, is_extended_id=m.is_extended_id,
                       dlc=m.dlc, data=data)


def _beyond_range(network: Network, name: str, m: can.Message) -> bytes:
    """``m``'s payload with its first signal that can carry it at a raw value beyond its DBC range, CRC fixed."""
    message = network.message(name)
    raw = message.decode(m.data, decode_choices=False, scaling=False)
    for s in message.signals:
        if s.name in ("CRC", "Counter"):
            continue
        hi_raw = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
        if hi_raw * s.scale + s.offset > s.maximum + s.scale:
            raw[s.name] = hi_raw
            break
    data = bytearray(message.encode(raw, scaling=False, strict=False))
    data[0] = network.crc(bytes(data[1:]), name)
    return bytes(data)
