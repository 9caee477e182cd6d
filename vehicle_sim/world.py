"""The traffic scene: other vehicles' trajectories and the ground-truth gap to the ego car.

Targets follow their scenario profiles regardless of the ego car, so their whole
trajectories are integrated up front on the simulation grid (vectorised); the
per-step loop only indexes. Lanes are 3.5 m wide, +1 to the left; the ego car
stays in lane 0. Gaps are bumper to bumper.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from vehicle_sim.scenario import Scenario

LANE_WIDTH_M = 3.5
CAR_WIDTH_M = 1.8  # two cars of this width overlap laterally when their centres are closer than it


@dataclass(frozen=True)
class Trajectories:
    """Per target (rows) and step (columns): rear-bumper position, speed, lateral offset."""

    x_m: np.ndarray
    v_mps: np.ndarray
    y_m: np.ndarray


def target_trajectories(sc: Scenario, dt_s: float, n_steps: int) -> Trajectories:
    t = np.arange(n_steps) * dt_s
    shape = (len(sc.targets), n_steps)
    x, v, y = np.zeros(shape), np.zeros(shape), np.zeros(shape)
    for i, tg in enumerate(sc.targets):
        vi = np.maximum(np.interp(t, tg.speed_t_s, tg.speed_mps)
                        + tg.sine_amplitude_mps * np.sin(2.0 * np.pi * t / tg.sine_period_s), 0.0)
        v[i] = vi
        x[i, 0] = tg.initial_gap_m
        x[i, 1:] = tg.initial_gap_m + np.cumsum(0.5 * (vi[1:] + vi[:-1]) * dt_s)
        lane = np.full(n_steps, float(tg.lane))
        if tg.lane_change_at_s is not None:
            u = np.clip((t - tg.lane_change_at_s) / tg.lane_change_duration_s, 0.0, 1.0)
            lane = tg.lane + (tg.lane_change_to - tg.lane) * (0.5 - 0.5 * np.cos(np.pi * u))
        y[i] = lane * LANE_WIDTH_M
    return Trajectories(x, v, y)
