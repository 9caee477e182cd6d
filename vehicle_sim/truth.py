"""Ground truth: what really happened, recorded for the summary and the plots.

Rows are kept every ``record_dt`` (10 ms by default); the minimum gap and the
collision flag are tracked at every integration step, so a brief contact between
two recorded rows is not missed. Saved as one ``.npz``: the ego columns below,
``target_*`` arrays (one row per target), and a JSON ``meta`` string.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

COLUMNS = ("t_s", "ego_x_m", "ego_speed_mps", "ego_accel_mps2", "gap_m", "lead_speed_mps",
           "throttle_cmd_v", "brake_cmd_bar", "brake_actual_bar")


class TruthRecorder:
    def __init__(self):
        self.rows: list[tuple[float, ...]] = []
        self.min_gap_m = math.inf
        self.collision = False
        self.t0_epoch = 0.0

    def step(self, t_s, gap_m, keep, s, lead_v, throttle_v, brake_bar) -> None:
        if gap_m < self.min_gap_m:
            self.min_gap_m = gap_m
            if gap_m <= 0.0:
                self.collision = True
        if keep:
            self.rows.append((t_s, s.x_m, s.v_mps, s.a_mps2, gap_m, lead_v, throttle_v, brake_bar, s.brake_bar))

    def arrays(self) -> dict[str, np.ndarray]:
        data = np.asarray(self.rows, dtype=float).reshape(-1, len(COLUMNS))
        return {c: data[:, i] for i, c in enumerate(COLUMNS)}

    def meta(self) -> dict:
        return {"min_gap_m": self.min_gap_m, "collision": self.collision, "t0_epoch": self.t0_epoch}


def save(path: str | Path, arrays: dict[str, np.ndarray], meta: dict) -> None:
    np.savez(path, **arrays, meta=json.dumps(meta))


def load(path: str | Path) -> tuple[dict[str, np.ndarray], dict]:
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files if k != "meta"}
        meta = json.loads(str(z["meta"]))
    return arrays, meta
