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
    INPUT_STALE = 2    # lost: no good frame within its timeout
    E2E_CRC = 3
    E2E_REPEATED = 4   # the counter stands still: a frozen sender
    IMPLAUSIBLE = 5    # intact frames whose content contradicts another input
    E2E_SEQUENCE = 6   # counter jumps: a replayed frame or a second sender on the id
    OUT_OF_RANGE = 7   # a value outside its DBC range
    ID_CONFLICT = 8    # another node sends one of the ECU's own frames


class FaultSource(enum.IntEnum):
    """Raw values of ACC_STATUS.FaultSource: which input group failed (or is degraded)."""

    NONE = 0
    VEHICLE_STATE = 1
    WHEEL_SPEEDS = 2
    DRIVER = 3
    RADAR = 4
    CAMERA = 5
    ACTUATORS = 6   # the brake does not do what the ECU asks, or brakes unasked
    OWN_FRAMES = 7  # ACC_THROTTLE, ACC_BRAKE or ACC_STATUS from another sender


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
    gap_m: float = 0.0            # to the selected target (0: none); not sent, measured over XCP
    rel_speed_mps: float = 0.0    # lead minus ego (0: no target)
