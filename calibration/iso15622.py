"""ISO 15622 limits as commonly cited, checked on a run's ground truth.

- Automatic deceleration averaged over any 2 s: at most 3.5 m/s^2 above 20 m/s,
  5 m/s^2 below 5 m/s, linear in between.
- Jerk, as the average rate of change of acceleration over any 1 s: at most
  2.5 m/s^3 above 20 m/s, 5 m/s^3 below 5 m/s, linear in between.
- Time gap in steady following: at least 0.8 s.

They bind normal ACC operation only: windows are checked where the ECU reported
CRUISE, FOLLOW or STANDSTILL throughout and no emergency braking was on (nor had
been for ``AEB_SETTLE_S``); the driver's own braking and the AEB are exempt, as in
the standard. We read the standard's limits from secondary sources (the text is
not public); the speed interpolation is how they are commonly stated.
"""

from __future__ import annotations

import numpy as np

DECEL_WINDOW_S, JERK_WINDOW_S = 2.0, 1.0
LOW_SPEED_MPS, HIGH_SPEED_MPS = 5.0, 20.0
DECEL_LIMIT_MPS2 = (5.0, 3.5)  # at LOW_SPEED_MPS, HIGH_SPEED_MPS
JERK_LIMIT_MPS3 = (5.0, 2.5)
MIN_TIME_GAP_S = 0.8
AEB_SETTLE_S = 1.0
# Steady following: the gap is the driver's setting only when nothing is changing.
STEADY_REL_SPEED_MPS, STEADY_ACCEL_MPS2, STEADY_MIN_SPEED_MPS = 0.5, 0.3, 5.0


def _limit(speed_mps: np.ndarray, at: tuple[float, float]) -> np.ndarray:
    return np.interp(speed_mps, (LOW_SPEED_MPS, HIGH_SPEED_MPS), at)


def _max(x: np.ndarray) -> float:
    return float(x.max()) if x.size else 0.0


def _windows(ok: np.ndarray, n: int) -> np.ndarray:
    """Start indices i such that ok[i : i + n + 1] all hold."""
    if ok.size <= n:
        return np.zeros(0, dtype=int)
    bad = np.concatenate(([0], np.cumsum(~ok)))
    starts = np.arange(ok.size - n)
    return starts[bad[starts + n + 1] - bad[starts] == 0]


def check(t_s: np.ndarray, speed_mps: np.ndarray, accel_mps2: np.ndarray, gap_m: np.ndarray,
          lead_speed_mps: np.ndarray, automatic: np.ndarray, following: np.ndarray, aeb: np.ndarray) -> dict:
    """Worst values and pass/fail for each limit; the boolean arrays are per truth sample."""
    dt = float(t_s[1] - t_s[0]) if t_s.size > 1 else 1.0
    settle = int(round(AEB_SETTLE_S / dt))
    aeb_recent = np.convolve(aeb.astype(float), np.ones(settle + 1), mode="full")[: aeb.size] > 0
    normal = automatic & ~aeb_recent

    n2 = int(round(DECEL_WINDOW_S / dt))
    i = _windows(normal, n2)
    decel = -(speed_mps[i + n2] - speed_mps[i]) / DECEL_WINDOW_S
    decel_lim = _limit(0.5 * (speed_mps[i] + speed_mps[i + n2]), DECEL_LIMIT_MPS2)
    n1 = int(round(JERK_WINDOW_S / dt))
    j = _windows(normal, n1)
    jerk = np.abs(accel_mps2[j + n1] - accel_mps2[j]) / JERK_WINDOW_S
    jerk_lim = _limit(0.5 * (speed_mps[j] + speed_mps[j + n1]), JERK_LIMIT_MPS3)

    steady = (normal & following & np.isfinite(gap_m) & (speed_mps > STEADY_MIN_SPEED_MPS)
              & (np.abs(lead_speed_mps - speed_mps) < STEADY_REL_SPEED_MPS) & (np.abs(accel_mps2) < STEADY_ACCEL_MPS2))
    with np.errstate(invalid="ignore", divide="ignore"):
        tg = np.where(steady, gap_m / speed_mps, np.inf)
    min_tg = float(tg.min()) if steady.any() else None
    return {
        "max_decel_2s_mps2": _max(decel),
        "decel_use": _max(decel / decel_lim),  # worst fraction of the limit used
        "max_jerk_1s_mps3": _max(jerk),
        "jerk_use": _max(jerk / jerk_lim),
        "min_steady_time_gap_s": min_tg,
        "decel_ok": bool((decel <= decel_lim).all()),
        "jerk_ok": bool((jerk <= jerk_lim).all()),
        "time_gap_ok": min_tg is None or min_tg >= MIN_TIME_GAP_S,
    }
