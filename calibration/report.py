"""report.png: gap and desired gap, speeds, acceleration, throttle, brake (AEB shaded) and mode (FCW shaded)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; no display on a bench PC or CI
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from acc_ecu.signals import Mode  # noqa: E402
from calibration.summary import Series  # noqa: E402


def plot_run(path: str | Path, title: str, truth: dict[str, np.ndarray], ser: dict[str, Series]) -> None:
    t = truth["t_s"]
    st, thr, brk = ser["ACC_STATUS"], ser["ACC_THROTTLE"], ser["ACC_BRAKE"]
    fig, ax = plt.subplots(6, 1, figsize=(10, 13), sharex=True)
    gap = np.where(np.isfinite(truth["gap_m"]), truth["gap_m"], np.nan)
    ax[0].plot(t, gap, label="gap (truth)")
    ax[0].step(st.t_s, st.values.get("DesiredGap", []), where="post", label="desired gap (ECU)")
    ax[0].set_ylabel("m")
    ax[1].plot(t, truth["ego_speed_mps"], label="ego")
    ax[1].plot(t, truth["lead_speed_mps"], label="in-lane lead")
    ax[1].step(st.t_s, st.values.get("SetSpeed", []), where="post", label="set speed", ls=":")
    ax[1].set_ylabel("m/s")
    ax[2].plot(t, truth["ego_accel_mps2"], label="ego (truth)")
    ax[2].step(st.t_s, st.values.get("AccelRequest", []), where="post", label="requested (ECU)")
    ax[2].set_ylabel("m/s²")
    ax[3].step(thr.t_s, thr.values.get("ThrottleVoltage", []), where="post", label="throttle")
    ax[3].set_ylabel("V")
    ax[4].step(brk.t_s, brk.values.get("BrakePressure", []), where="post", label="brake command")
    ax[4].plot(t, truth["brake_actual_bar"], label="brake line (truth)")
    if "EmergencyBrake" in brk.values:
        ax[4].fill_between(brk.t_s, 0, 1, where=brk.values["EmergencyBrake"] > 0.5, step="post", alpha=0.25,
                           color="red", transform=ax[4].get_xaxis_transform(), label="AEB")
    ax[4].set_ylabel("bar")
    ax[5].step(st.t_s, st.values.get("Mode", []), where="post", label="mode")
    if "FCW" in st.values:
        ax[5].fill_between(st.t_s, 0, 1, where=st.values["FCW"] > 0.5, step="post", alpha=0.25, color="orange",
                           transform=ax[5].get_xaxis_transform(), label="FCW")
    ax[5].set_yticks([m.value for m in Mode], [m.name for m in Mode])
    ax[5].set_xlabel("scenario time (s)")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(loc="upper right", fontsize=8)
    ax[0].set_title(title)
    ax[-1].set_xlim(0.0, t[-1] if t.size else 1.0)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
