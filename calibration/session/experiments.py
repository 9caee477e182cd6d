"""What one evaluation runs and measures: a scenario in SIL or a throttle step experiment (worker side).

A candidate parameter set is judged on several jobs (one per tuning scenario or step); each
job is a plain picklable record run by :func:`run` in a pool worker, and returns only numbers
(and, for the report's overlays, a trace at 20 Hz), so results are cheap to send back and to
store in session.json.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from acc_ecu.params import EcuParams
from acc_ecu.signals import ENGAGED_MODES
from calibration.session.steps import StepSpec, run_step
from calibration.sil import run_sil
from calibration.summary import ccs_acc_switches, ecu_series, following_errors, summarize
from dbc import Network
from hilbase.errors import UserError
from vehicle_sim.scenario import Scenario
from vehicle_sim.vehicle import VehicleParams

TRACE_EVERY = 5  # truth rows (10 ms) per trace sample: 20 Hz is plenty for an overlay

_NETWORK: Network | None = None


def init_worker(dbc_path: str | None) -> None:
    """Pool initializer: load the network once per worker process."""
    global _NETWORK
    _NETWORK = Network.load(dbc_path)


@dataclass(frozen=True, kw_only=True)
class Job:
    """One scenario run or one step experiment of one candidate."""

    params: EcuParams
    vehicle: VehicleParams
    tick_s: float
    scenario: Scenario | None = None
    step: StepSpec | None = None
    trace: bool = False

    @property
    def label(self) -> str:
        return self.scenario.name if self.scenario is not None else self.step.label


def run(job: Job) -> dict:
    """The job's metrics (see :func:`scenario_metrics`, :func:`step_metrics`), or ``{"refused": why}`` when the
    ECU refuses the candidate as it builds its controllers (an ALQG box that cannot meet its sum constraint):
    checks that only the build can make."""
    network = _NETWORK or Network.load()
    try:
        if job.step is not None:
            return step_metrics(job, network)
        return scenario_metrics(job, network)
    except UserError as e:
        return {"label": job.label, "refused": str(e)}


def step_metrics(job: Job, network: Network) -> dict:
    r = run_step(job.step, job.params, job.vehicle, job.tick_s, network)
    out = {"label": job.label, "rise_s": r.rise_s, "overshoot": r.overshoot, "iae_mps": r.iae_mps}
    if job.trace:
        out["trace"] = {"t_s": r.t_s[::TRACE_EVERY].tolist(), "accel_mps2": r.accel_mps2[::TRACE_EVERY].tolist()}
    return out


def _mean_square(x: np.ndarray) -> float | None:
    return float(np.mean(x * x)) if x.size else None


def scenario_metrics(job: Job, network: Network) -> dict:
    """The run's summary KPIs plus what the objectives need.

    ms_*: mean squares of distance error, relative speed, acceleration and jerk while following
    (None if the car never followed); accel_tracking_rms_mps2: the ECU's demand against the
    car's true acceleration while engaged; gap_overshoot_m: see :func:`gap_overshoot_m`.
    """
    sc = job.scenario
    data = run_sil(sc, job.params, job.vehicle, job.tick_s, network, epoch=0.0)
    ser = ecu_series(data.frames, network, data.truth_meta["t0_epoch"])
    s = summarize(sc.name, job.params.controller, data.truth, data.truth_meta, ser, len(data.frames), data.tick)
    truth = data.truth
    t = truth["t_s"]
    status = ser["ACC_STATUS"].between(0.0, float(t[-1]))
    d_err, v_rel = following_errors(truth, status)
    following = np.isfinite(d_err)
    a = truth["ego_accel_mps2"]
    engaged = np.isin(status.at(t, "Mode", before=-1), ENGAGED_MODES)
    a_req = status.at(t, "AccelRequest", before=0.0)
    track = a_req[engaged] - a[engaged]
    out = {"label": sc.name, **{k: s[k] for k in (
        "collision", "min_gap_m", "min_ttc_s", "rms_distance_error_m", "max_abs_distance_error_m",
        "rms_rel_speed_mps", "jerk_p95_mps3", "mode_switches", "actuator_switches", "actuator_alternations",
        "fault_count", "aeb_count",
        "final_speed_mps")},
        "ms_d_err_m2": _mean_square(d_err[following]), "ms_v_rel_m2ps2": _mean_square(v_rel[following]),
        "ms_accel_m2ps4": _mean_square(a[following]),
        "ms_jerk_m2ps6": _mean_square((np.diff(a) / np.diff(t))[following[1:] & following[:-1]]) if t.size > 1 else None,
        "accel_tracking_rms_mps2": float(np.sqrt(np.mean(track * track))) if track.size else None,
        "ccs_acc_switches": ccs_acc_switches(status),
        "gap_overshoot_m": gap_overshoot_m(d_err)}
    if job.trace:
        k = slice(0, t.size, TRACE_EVERY)
        gap = np.where(np.isfinite(truth["gap_m"]), truth["gap_m"], np.nan)
        out["trace"] = {"t_s": t[k].tolist(), "gap_m": _json_floats(gap[k]),
                        "desired_gap_m": _json_floats(status.at(t, "DesiredGap")[k]),
                        "ego_speed_mps": truth["ego_speed_mps"][k].tolist(),
                        "lead_speed_mps": _json_floats(truth["lead_speed_mps"][k]),
                        "accel_mps2": a[k].tolist(), "accel_request_mps2": a_req[k].tolist()}
    return out


def gap_overshoot_m(d_err_m: np.ndarray) -> float:
    """How far the gap opened beyond the desired gap while following, once the car had reached the desired
    gap (d_err <= 0) in that stretch of following: an approach from far is not an overshoot, the gap
    growing past d_des again before speed control takes over is (the excursion t_safety allows)."""
    worst = 0.0
    reached = False
    for e in d_err_m:
        if not np.isfinite(e):
            reached = False  # not following: a new stretch begins
        elif reached:
            worst = max(worst, float(e))
        elif e <= 0.0:
            reached = True
    return worst


def _json_floats(x: np.ndarray) -> list[float | None]:
    """NaN (no lead, no frame yet) as None, which JSON can hold."""
    return [None if not np.isfinite(v) else float(v) for v in x]
