"""Radar and camera models: ground truth plus seeded Gaussian noise, as object lists.

Radar: up to 4 objects, nearest first, within 150 m and +/-45 deg; range
sigma 0.1 m, range rate 0.05 m/s, lateral 0.05 m. Camera: up to 2 objects within
80 m and +/-25 deg; distance sigma 0.1 m + 2 % of distance, relative speed
0.2 m/s + 1 %, a lane assignment from the true lateral offset, class car,
confidence 90 %. Each object keeps its target's index as object ID (a tracker's
persistent ID). Noise values are our choice (the report only says "high
frequency Gaussian white noise") and are switched off with ``noise = false``.
"""

from __future__ import annotations

import math

import numpy as np

from vehicle_sim.world import LANE_WIDTH_M

RADAR_SLOTS, CAMERA_SLOTS = 4, 2
RADAR_RANGE_M, RADAR_FOV_RAD = 150.0, math.radians(45.0)
CAMERA_RANGE_M, CAMERA_FOV_RAD = 80.0, math.radians(25.0)
LANE_EGO, LANE_LEFT, LANE_RIGHT = 1, 2, 3
CLASS_CAR = 1


class Sensors:
    def __init__(self, noise: bool, seed: int):
        self.noise = noise
        self.rng = np.random.default_rng(seed)

    def _n(self, sigma: float) -> float:
        return float(self.rng.normal(0.0, sigma)) if self.noise else 0.0

    @staticmethod
    def _visible(gaps, ys, max_range, fov):
        seen = [(g, i) for i, (g, y) in enumerate(zip(gaps, ys))
                if 0.0 < g <= max_range and math.atan2(abs(y), g) <= fov]
        return [i for _, i in sorted(seen)]

    def radar(self, gaps, rel_speeds, ys) -> list[dict]:
        out = []
        for i in self._visible(gaps, ys, RADAR_RANGE_M, RADAR_FOV_RAD)[:RADAR_SLOTS]:
            out.append({"ObjectID": i + 1, "Range": gaps[i] + self._n(0.1),
                        "RangeRate": rel_speeds[i] + self._n(0.05), "LateralOffset": ys[i] + self._n(0.05),
                        "Valid": 1, "Measured": 1})
        return out + [{"Valid": 0}] * (RADAR_SLOTS - len(out))

    def camera(self, gaps, rel_speeds, ys) -> list[dict]:
        out = []
        for i in self._visible(gaps, ys, CAMERA_RANGE_M, CAMERA_FOV_RAD)[:CAMERA_SLOTS]:
            y = ys[i]
            lane = LANE_EGO if abs(y) < 0.5 * LANE_WIDTH_M else (LANE_LEFT if y > 0 else LANE_RIGHT)
            out.append({"ObjectID": i + 1, "Distance": gaps[i] + self._n(0.1 + 0.02 * gaps[i]),
                        "RelSpeed": rel_speeds[i] + self._n(0.2 + 0.01 * gaps[i]), "Lane": lane,
                        "Class": CLASS_CAR, "Confidence": 90, "Valid": 1})
        return out + [{"Valid": 0}] * (CAMERA_SLOTS - len(out))

    def vehicle(self, v_mps: float, a_mps2: float, brake_bar: float) -> dict:
        return {"EgoSpeed": v_mps + self._n(0.02), "LongAccel": a_mps2 + self._n(0.05),
                "BrakePressureActual": brake_bar, "Standstill": int(v_mps < 0.01)}

    def wheels(self, v_mps: float) -> dict:
        return {k: v_mps + self._n(0.03) for k in ("WheelSpeedFL", "WheelSpeedFR", "WheelSpeedRL", "WheelSpeedRR")}
