"""Plain data the ECU stack consumes and produces, in SI units.

The node turns decoded frames into :class:`EcuInputs` and :class:`EcuOutputs`
back into frames; nothing in between knows about CAN.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class Mode(enum.IntEnum):
    """ACC mode, with the raw values of ACC_STATUS.Mode."""

    OFF = 0
    STANDBY = 1
    CRUISE = 2
    FOLLOW = 3
    STANDSTILL = 4
    FAULT = 5


# ACC is engaged and in control in these (the driver's pedals and the AEB may still step in).
ENGAGED_MODES = (Mode.CRUISE, Mode.FOLLOW, Mode.STANDSTILL)


class FaultReason(enum.IntEnum):
    """Raw values of ACC_STATUS.FaultReason."""

    NONE = 0
    INPUT_MISSING = 1
    INPUT_STALE = 2
    E2E_CRC = 3
    E2E_COUNTER = 4
    IMPLAUSIBLE = 5


class FaultSource(enum.IntEnum):
    """Raw values of ACC_STATUS.FaultSource: which input group failed."""

    NONE = 0
    VEHICLE_STATE = 1
    WHEEL_SPEEDS = 2
    DRIVER = 3
    RADAR = 4
    CAMERA = 5


@dataclass(frozen=True, slots=True)
class RadarObject:
    range_m: float
    range_rate_mps: float
    lateral_m: float
    object_id: int


@dataclass(frozen=True, slots=True)
class CameraObject:
    distance_m: float
    rel_speed_mps: float
    lane: int  # raw CAMERA_OBJ.Lane: 0 unknown, 1 ego, 2 left, 3 right
    confidence_pct: float
    object_id: int


CAMERA_LANE_EGO = 1


@dataclass(frozen=True, slots=True)
class DriverInputs:
    main_switch: bool = False
    set_button: bool = False
    resume_button: bool = False
    cancel_button: bool = False
    set_speed_request_mps: float = 0.0
    time_gap_s: float = 0.0  # 0 = no setting received yet
    brake_pedal: bool = False
    accel_pedal_pct: float = 0.0


@dataclass(frozen=True, slots=True)
class EcuInputs:
    """One tick's view of the world; ``fault`` is set when an input is missing or stale."""

    speed_mps: float
    accel_mps2: float
    driver: DriverInputs
    radar: tuple[RadarObject, ...]
    camera: tuple[CameraObject, ...]
    fault: FaultReason = FaultReason.NONE
    fault_source: FaultSource = FaultSource.NONE


@dataclass(frozen=True, slots=True)
class EcuOutputs:
    throttle_v: float
    throttle_active: bool
    brake_bar: float
    brake_active: bool
    mode: Mode
    target_detected: bool
    set_speed_mps: float
    time_gap_s: float
    accel_request_mps2: float
    desired_gap_m: float
    fault: FaultReason
    fault_source: FaultSource
    take_over_request: bool = False
    fcw: bool = False
    emergency_brake: bool = False
