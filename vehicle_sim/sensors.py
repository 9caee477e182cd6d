"""Radar and camera models: ground truth plus seeded Gaussian noise, as object lists.

Radar: up to 4 objects, nearest first, within 150 m and +/-45 deg. Camera: up to
2 objects within 80 m and +/-25 deg, with a lane assignment from the true lateral
offset, class car, confidence 90 %. Each object keeps its target's index as
object ID (a tracker's persistent ID). The noise levels (:class:`SensorNoise`) are
our choice, since the report only says "high frequency Gaussian white noise";
a scenario's ``[sensors]`` table sets them, and ``noise = false`` switches all off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hilbase.params import param
from vehicle_sim.world import LANE_WIDTH_M

RADAR_SLOTS, CAMERA_SLOTS = 4, 2
RADAR_RANGE_M, RADAR_FOV_RAD = 150.0, math.radians(45.0)
CAMERA_RANGE_M, CAMERA_FOV_RAD = 80.0, math.radians(25.0)
LANE_EGO, LANE_LEFT, LANE_RIGHT = 1, 2, 3
CLASS_CAR = 1
WHEELS = ("WheelSpeedFL", "WheelSpeedFR", "WheelSpeedRL", "WheelSpeedRR")


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of the white noise on each measurement."""

    radar_range_m: float = param(0.1, 0.0, 10.0, "m", "radar range")
    radar_range_rate_mps: float = param(0.05, 0.0, 5.0, "m/s", "radar range rate")
    radar_lateral_m: float = param(0.05, 0.0, 5.0, "m", "radar lateral offset")
    camera_distance_m: float = param(0.1, 0.0, 10.0, "m", "camera distance, constant part")
    camera_distance_per_m: float = param(0.02, 0.0, 0.5, "m/m", "camera distance, part growing with distance")
    camera_rel_speed_mps: float = param(0.2, 0.0, 5.0, "m/s", "camera relative speed, constant part")
    camera_rel_speed_per_m: float = param(0.01, 0.0, 0.5, "(m/s)/m", "camera relative speed, growth with distance")
    speed_mps: float = param(0.02, 0.0, 2.0, "m/s", "vehicle speed")
    accel_mps2: float = param(0.05, 0.0, 2.0, "m/s^2", "longitudinal acceleration")
    wheel_speed_mps: float = param(0.03, 0.0, 2.0, "m/s", "each wheel speed")


class Sensors:
    def __init__(self, noise: bool, seed: int, sigma: SensorNoise = SensorNoise()):
        self.noise, self.sigma = noise, sigma
        self.rng = np.random.default_rng(seed)

    def _n(self, sigma: float) -> float:
        return float(self.rng.normal(0.0, sigma)) if self.noise else 0.0

    @staticmethod
    def _visible(gaps, ys, max_range, fov):
        seen = [(g, i) for i, (g, y) in enumerate(zip(gaps, ys))
                if 0.0 < g <= max_range and math.atan2(abs(y), g) <= fov]
        return [i for _, i in sorted(seen)]

    def radar(self, gaps, rel_speeds, ys) -> list[dict]:
        sg, out = self.sigma, []
        for i in self._visible(gaps, ys, RADAR_RANGE_M, RADAR_FOV_RAD)[:RADAR_SLOTS]:
            out.append({"ObjectID": i + 1, "Range": gaps[i] + self._n(sg.radar_range_m),
                        "RangeRate": rel_speeds[i] + self._n(sg.radar_range_rate_mps),
                        "LateralOffset": ys[i] + self._n(sg.radar_lateral_m), "Valid": 1, "Measured": 1})
        return out + [{"Valid": 0}] * (RADAR_SLOTS - len(out))

    def camera(self, gaps, rel_speeds, ys) -> list[dict]:
        sg, out = self.sigma, []
        for i in self._visible(gaps, ys, CAMERA_RANGE_M, CAMERA_FOV_RAD)[:CAMERA_SLOTS]:
            g, y = gaps[i], ys[i]
            lane = LANE_EGO if abs(y) < 0.5 * LANE_WIDTH_M else (LANE_LEFT if y > 0 else LANE_RIGHT)
            out.append({"ObjectID": i + 1,
                        "Distance": g + self._n(sg.camera_distance_m + sg.camera_distance_per_m * g),
                        "RelSpeed": rel_speeds[i] + self._n(sg.camera_rel_speed_mps + sg.camera_rel_speed_per_m * g),
                        "Lane": lane, "Class": CLASS_CAR, "Confidence": 90, "Valid": 1})
        return out + [{"Valid": 0}] * (CAMERA_SLOTS - len(out))

    def vehicle(self, v_mps: float, a_mps2: float, brake_bar: float) -> dict:
        return {"EgoSpeed": v_mps + self._n(self.sigma.speed_mps), "LongAccel": a_mps2 + self._n(self.sigma.accel_mps2),
                "BrakePressureActual": brake_bar, "Standstill": int(v_mps < 0.01)}

    def wheels(self, v_mps: float) -> dict:
        return {k: v_mps + self._n(self.sigma.wheel_speed_mps) for k in WHEELS}
