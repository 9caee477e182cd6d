"""Ground truth: what really happened, for the summary and the plots.

The simulator appends the ego state at every integration step (cheap: one tuple);
:meth:`TruthRecorder.finish` then works out, vectorised over all steps, the gap to
the nearest vehicle in the ego car's path, the collision flag and the minimum gap
(at full resolution, so a brief contact is not missed), and keeps rows every
``record_every`` steps. Saved as one ``.npz``: the columns below, ``target_*``
arrays (one row per target) and a JSON ``meta`` string.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

COLUMNS = ("t_s", "ego_x_m", "ego_speed_mps", "ego_accel_mps2", "gap_m", "lead_speed_mps",
           "throttle_cmd_v", "brake_cmd_bar", "brake_actual_bar")


class TruthRecorder:
    def __init__(self, dt_s: float, record_every: int):
        self.dt_s, self.record_every = dt_s, record_every
        self.steps: list[tuple[float, float, float, float, float, float]] = []
        self.t0_epoch = 0.0

    def step(self, x_m, v_mps, a_mps2, throttle_v, brake_cmd_bar, brake_bar) -> None:
        self.steps.append((x_m, v_mps, a_mps2, throttle_v, brake_cmd_bar, brake_bar))

    def finish(self, target_x_m: np.ndarray, target_v_mps: np.ndarray, target_y_m: np.ndarray,
               behind_m: np.ndarray, overlap_m: float) -> tuple[dict[str, np.ndarray], dict]:
        """Arrays and meta of everything recorded; targets are (n_targets, >= n_steps) arrays."""
        ego = np.asarray(self.steps, dtype=float).reshape(-1, 6)
        n = ego.shape[0]
        gaps = target_x_m[:, :n] - ego[:, 0]
        in_path = (gaps > behind_m[:, None]) & (np.abs(target_y_m[:, :n]) < overlap_m)
        gaps = np.where(in_path, gaps, np.inf)
        if gaps.shape[0]:
            nearest = np.argmin(gaps, axis=0)
            gap = gaps[nearest, np.arange(n)]
            lead_v = np.where(np.isfinite(gap), target_v_mps[nearest, np.arange(n)], np.nan)
        else:
            gap, lead_v = np.full(n, np.inf), np.full(n, np.nan)
        min_gap = float(gap.min()) if n else float("inf")
        keep = slice(0, n, self.record_every)
        t = np.arange(n)[keep] * self.dt_s
        arrays = dict(zip(COLUMNS, (t, ego[keep, 0], ego[keep, 1], ego[keep, 2], gap[keep], lead_v[keep],
                                    ego[keep, 3], ego[keep, 4], ego[keep, 5])))
        arrays.update(target_x_m=target_x_m[:, :n][:, keep], target_speed_mps=target_v_mps[:, :n][:, keep],
                      target_y_m=target_y_m[:, :n][:, keep])
        return arrays, {"min_gap_m": min_gap, "collision": bool(min_gap <= 0.0), "t0_epoch": self.t0_epoch}


def save(path: str | Path, arrays: dict[str, np.ndarray], meta: dict) -> None:
    """Written to a temporary file and renamed: a reader never sees half a file, even if this one is killed."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp.npz")
    np.savez(tmp, **arrays, meta=json.dumps(meta))
    os.replace(tmp, p)


def load(path: str | Path) -> tuple[dict[str, np.ndarray], dict]:
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files if k != "meta"}
        meta = json.loads(str(z["meta"]))
    return arrays, meta
