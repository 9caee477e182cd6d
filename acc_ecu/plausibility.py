"""Plausibility: intact, in-sequence frames whose content contradicts the physics or another input.

E2E catches corrupted, frozen and foreign frames, but not a sender whose counter
moves while its data stands still, nor an actuator that does not act. These
cross-checks do, once the contradiction is large enough to matter:

- **speed**: VEHICLE_STATE's speed against the mean of the four wheel speeds
  (the two come from different frames, so a frozen one shows as soon as the car
  changes speed);
- **objects**: a tracked radar or camera object whose range rate says it moves
  while all it reports (range, rate, offset) stands still over several new
  frames (one signal alone can repeat by chance under sensor noise);
- **brake**: the line pressure (VEHICLE_STATE) not building while the ECU asks
  for pressure, or pressure the ECU did not ask for (with the pedal released):
  a brake that does not follow, or a second source of brake requests.

Pure: ``step_plausibility(observed, state) -> (source, state)``; a verdict holds
for ``hold_s`` after its condition clears, so it does not flicker.
"""

from __future__ import annotations

from dataclasses import dataclass

from acc_ecu.signals import FaultSource
from hilbase.params import param


@dataclass(frozen=True)
class PlausibilityParams:
    """Thresholds of the cross-checks; each guards against a fault E2E cannot see."""

    speed_tolerance_mps: float = param(1.0, 0.1, 10.0, "m/s",
                                       "vehicle speed and mean wheel speed may differ by this (plus 5 % of speed)")
    speed_debounce_s: float = param(0.3, 0.0, 5.0, "s", "... for this long before the speed is implausible")
    object_frozen_frames: int = param(3, 2, 50, "frames",
                                      "a moving object's report unchanged over this many new frames: implausible")
    object_min_rate_mps: float = param(0.5, 0.1, 10.0, "m/s", "an object counts as moving above this range rate")
    brake_min_bar: float = param(5.0, 0.5, 50.0, "bar", "brake requests below this are not checked for response")
    brake_response_share: float = param(0.3, 0.05, 0.95, "-",
                                        "line pressure below this share of the request ...")
    brake_response_s: float = param(0.5, 0.1, 5.0, "s", "... for this long: the brake does not follow")
    brake_unasked_bar: float = param(10.0, 1.0, 100.0, "bar",
                                     "line pressure above this with no request and the pedal released ...")
    brake_unasked_s: float = param(0.5, 0.1, 5.0, "s", "... for this long: something else is braking")
    hold_s: float = param(1.0, 0.0, 10.0, "s", "a plausibility fault holds this long after its condition clears")
    id_conflict_frames: int = param(2, 1, 100, "frames",
                                    "this many of the ECU's own frames from another sender within the window ...")
    id_conflict_window_s: float = param(1.0, 0.05, 10.0, "s", "... is an id conflict, held for the window")


@dataclass(frozen=True, slots=True, kw_only=True)
class ObjectSample:
    """A new frame of one object slot this tick."""

    slot: int
    valid: bool
    object_id: int
    rate_mps: float
    report: tuple[float, ...]  # every signal the object carries


@dataclass(frozen=True, slots=True, kw_only=True)
class Observed:
    """What the cross-checks look at in one tick; ``None`` where the input is not usable."""

    speed_mps: float | None
    wheel_speeds_mps: tuple[float, ...] | None
    brake_actual_bar: float | None
    brake_pedal: bool
    brake_request_bar: float  # what the ECU asked for last tick (0 when not braking)
    radar: tuple[ObjectSample, ...] = ()   # new frames only
    camera: tuple[ObjectSample, ...] = ()


@dataclass(frozen=True, slots=True)
class Track:
    object_id: int = -1
    report: tuple[float, ...] = ()
    unchanged: int = 0


@dataclass(frozen=True, slots=True)
class PlausibilityState:
    speed_s: float = 0.0
    lag_s: float = 0.0
    unasked_s: float = 0.0
    radar: tuple[Track, ...] = ()
    camera: tuple[Track, ...] = ()
    verdict: FaultSource = FaultSource.NONE
    hold_s: float = 0.0


def _tracks(samples: tuple[ObjectSample, ...], tracks: tuple[Track, ...], p: PlausibilityParams) -> tuple[Track, ...]:
    if not samples:  # most ticks: no new object frame
        return tracks
    out = list(tracks) + [Track()] * (1 + max((s.slot for s in samples), default=-1) - len(tracks))
    for s in samples:
        t = out[s.slot]
        moving = s.valid and abs(s.rate_mps) >= p.object_min_rate_mps
        same = moving and s.object_id == t.object_id and s.report == t.report
        out[s.slot] = Track(s.object_id if s.valid else -1, s.report, t.unchanged + 1 if same else 0)
    return tuple(out)


def _frozen(tracks: tuple[Track, ...], p: PlausibilityParams) -> bool:
    return any(t.unchanged + 1 >= p.object_frozen_frames for t in tracks)


def step_plausibility(o: Observed, s: PlausibilityState, p: PlausibilityParams,
                      dt_s: float) -> tuple[FaultSource, PlausibilityState]:
    """This tick's plausibility verdict: the input group that contradicts the rest, or NONE."""
    speed_s = 0.0
    if o.speed_mps is not None and o.wheel_speeds_mps:
        wheels = sum(o.wheel_speeds_mps) / len(o.wheel_speeds_mps)
        if abs(o.speed_mps - wheels) > p.speed_tolerance_mps + 0.05 * abs(o.speed_mps):
            speed_s = s.speed_s + dt_s
    lag_s = unasked_s = 0.0
    if o.brake_actual_bar is not None:
        if o.brake_request_bar >= p.brake_min_bar and o.brake_actual_bar < p.brake_response_share * o.brake_request_bar:
            lag_s = s.lag_s + dt_s
        if o.brake_request_bar < 1.0 and not o.brake_pedal and o.brake_actual_bar > p.brake_unasked_bar:
            unasked_s = s.unasked_s + dt_s
    radar, camera = _tracks(o.radar, s.radar, p), _tracks(o.camera, s.camera, p)

    if speed_s > p.speed_debounce_s:
        now = FaultSource.VEHICLE_STATE
    elif lag_s > p.brake_response_s or unasked_s > p.brake_unasked_s:
        now = FaultSource.ACTUATORS
    elif _frozen(radar, p):
        now = FaultSource.RADAR
    elif _frozen(camera, p):
        now = FaultSource.CAMERA
    else:
        now = FaultSource.NONE
    if now is not FaultSource.NONE:
        verdict, hold = now, p.hold_s
    elif s.hold_s - dt_s > 0.0:
        verdict, hold = s.verdict, s.hold_s - dt_s
    else:
        verdict, hold = FaultSource.NONE, 0.0
    return verdict, PlausibilityState(speed_s, lag_s, unasked_s, radar, camera, verdict, hold)
