"""In-lane primary-target selection from radar and camera objects.

Radar gives range and range rate precisely but only a lateral offset; the camera
knows lanes. A radar object is in-lane when its offset is inside the lane, or when
it is just outside (by at most ``camera_lane_margin_m``, as a car is while it cuts
in) and a camera object at the same distance is assigned to the ego lane. A car
well inside the next lane stays out whatever the camera sees near it. The nearest
in-lane radar object wins; a confident ego-lane camera object is used alone only
when the radar has nothing in the lane (radar dropout), with its coarser range.
"""

from __future__ import annotations

from dataclasses import dataclass

from acc_ecu.params import PerceptionParams
from acc_ecu.signals import CAMERA_LANE_EGO, CameraObject, RadarObject


@dataclass(frozen=True, slots=True)
class Target:
    gap_m: float
    rel_speed_mps: float  # lead speed minus own speed
    object_id: int


def select_target(radar: tuple[RadarObject, ...], camera: tuple[CameraObject, ...],
                  p: PerceptionParams) -> Target | None:
    cam_ego = [c for c in camera if c.lane == CAMERA_LANE_EGO and c.confidence_pct >= p.camera_min_confidence_pct]
    best: Target | None = None
    for r in radar:
        if r.range_m <= 0.0 or r.range_m > p.max_range_m:
            continue
        lateral = abs(r.lateral_m)
        in_lane = lateral <= p.lane_half_width_m or (
            lateral <= p.lane_half_width_m + p.camera_lane_margin_m
            and any(abs(c.distance_m - r.range_m) <= p.match_distance_m for c in cam_ego))
        if in_lane and (best is None or r.range_m < best.gap_m):
            best = Target(r.range_m, r.range_rate_mps, r.object_id)
    if best is not None:
        return best
    for c in cam_ego:
        if 0.0 < c.distance_m <= p.max_range_m and (best is None or c.distance_m < best.gap_m):
            best = Target(c.distance_m, c.rel_speed_mps, 0x10 + c.object_id)
    return best
