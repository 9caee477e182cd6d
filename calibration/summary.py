"""KPIs of a run from the ground truth and the CAN trace, the same way for real-time and SIL.

Truth gives what happened (gaps, speeds, accelerations); the trace gives what the
ECU said it was doing (mode, desired gap, actuator frames). Trace frames are put on
the truth's time axis with t = timestamp - t0_epoch and held until the next one.
Only ECU frames inside the scenario's time span count. Mode switches are counted
from the ECU's first status frame after its start-up wait for inputs (leading
"InputMissing" faults are not switches).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable

import can
import numpy as np

from acc_ecu.signals import ENGAGED_MODES, FaultReason, FaultSource, Mode
from calibration import iso15622
from dbc import Integrity, Network

@dataclass
class Series:
    t_s: np.ndarray
    values: dict[str, np.ndarray]

    def at(self, t_s: np.ndarray, key: str, before=np.nan) -> np.ndarray:
        """Zero-order hold of ``key`` at times ``t_s`` (``before`` where no frame yet)."""
        if self.t_s.size == 0:
            return np.full(t_s.shape, before, dtype=float)
        idx = np.searchsorted(self.t_s, t_s, side="right") - 1
        out = self.values[key][np.clip(idx, 0, None)].astype(float)
        out[idx < 0] = before
        return out

    def nearest(self, t_s: np.ndarray, key: str, within_s: float, default=np.nan) -> np.ndarray:
        """Value of the frame nearest in time to each of ``t_s``, if one is within ``within_s``."""
        out = np.full(t_s.shape, default, dtype=float)
        if self.t_s.size == 0:
            return out
        hi = np.clip(np.searchsorted(self.t_s, t_s), 0, self.t_s.size - 1)
        lo = np.clip(hi - 1, 0, None)
        pick = np.where(np.abs(self.t_s[lo] - t_s) < np.abs(self.t_s[hi] - t_s), lo, hi)
        ok = np.abs(self.t_s[pick] - t_s) <= within_s
        out[ok] = self.values[key][pick[ok]]
        return out

    def between(self, t_from: float, t_to: float) -> "Series":
        keep = (self.t_s >= t_from) & (self.t_s <= t_to)
        return Series(self.t_s[keep], {k: v[keep] for k, v in self.values.items()})


def ecu_series(frames: Iterable[can.Message], network: Network, t0_epoch: float) -> dict[str, Series]:
    """Decoded ACC_STATUS, ACC_THROTTLE and ACC_BRAKE as time series."""
    wanted = {network.frame_id(n): n for n in ("ACC_STATUS", "ACC_THROTTLE", "ACC_BRAKE")}
    rows: dict[str, list] = {n: [] for n in wanted.values()}
    times: dict[str, list] = {n: [] for n in wanted.values()}
    for m in frames:
        name = wanted.get(m.arbitration_id)
        if name is None:
            continue
        dec = network.decode(m)
        if dec is None or dec.integrity is Integrity.CRC_ERROR:
            continue
        rows[name].append(dec.signals)
        times[name].append(m.timestamp - t0_epoch)
    out = {}
    for name in wanted.values():
        keys = rows[name][0].keys() if rows[name] else ()
        out[name] = Series(np.asarray(times[name], dtype=float),
                           {k: np.asarray([r[k] for r in rows[name]], dtype=float) for k in keys})
    return out


def _finite_or_none(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _after_start_up(status: Series) -> np.ndarray:
    """ACC_STATUS.Mode from the end of the ECU's start-up wait for its inputs."""
    mode, reason = status.values["Mode"], status.values["FaultReason"]
    booting = (mode == Mode.FAULT) & (reason == FaultReason.INPUT_MISSING)
    first = int(np.argmax(~booting)) if (~booting).any() else mode.size
    return mode[first:]


def mode_switches(status: Series) -> int:
    if status.t_s.size == 0:
        return 0
    m = _after_start_up(status)
    return int(np.count_nonzero(m[1:] != m[:-1]))


def ccs_acc_switches(status: Series) -> int:
    """Hand-overs between speed control (CRUISE) and distance control (FOLLOW) after start-up."""
    if status.t_s.size == 0:
        return 0
    m = _after_start_up(status)
    m = m[np.isin(m, (Mode.CRUISE, Mode.FOLLOW))]
    return int(np.count_nonzero(m[1:] != m[:-1]))


def fault_count(status: Series) -> int:
    """FAULTs begun after start-up: an input lost, stale or failing its E2E check."""
    return 0 if status.t_s.size == 0 else rising_edges(_after_start_up(status) == Mode.FAULT)


def _name(enum_type, value: float) -> str:
    try:
        return enum_type(int(value)).name
    except ValueError:
        return f"unknown {int(value)}"


def faults(status: Series) -> list[dict]:
    """Every FAULT after start-up: when, why, which input, how long, and what ACC did about it."""
    if status.t_s.size == 0:
        return []
    mode, t = status.values["Mode"], status.t_s
    first = mode.size - _after_start_up(status).size
    out = []
    k = first
    while k < mode.size:
        if mode[k] != Mode.FAULT:
            k += 1
            continue
        end = k
        while end < mode.size and mode[end] == Mode.FAULT:
            end += 1
        before = Mode(int(mode[k - 1])) if k > first else Mode.OFF
        tor = bool(np.any(status.values["TakeOverRequest"][k:end] > 0.5))
        if before in ENGAGED_MODES:
            action = (f"ACC was in {before.name}: throttle closed, brake request ramped out, "
                      + ("take-over requested" if tor else "no take-over request"))
        else:
            action = f"ACC was {before.name}: nothing to hand over; ACC unavailable while the fault lasted"
        out.append({"t_s": float(t[k]), "end_s": float(t[end]) if end < mode.size else None,
                    "reason": _name(FaultReason, status.values["FaultReason"][k]),
                    "source": _name(FaultSource, status.values["FaultSource"][k]),
                    "mode_before": before.name, "take_over_request": tor, "action": action})
        k = end
    return out


def degraded(status: Series) -> dict:
    """Episodes with an input degraded (late or failing one E2E check, last value held): count and seconds
    per source."""
    flag = status.values.get("InputDegraded")
    if flag is None or status.t_s.size < 2:
        return {"episodes": 0, "seconds": 0.0, "by_source": {}}
    on = flag > 0.5
    dt = np.diff(status.t_s, append=status.t_s[-1])
    by: dict[str, float] = {}
    for src in np.unique(status.values["FaultSource"][on]):
        by[_name(FaultSource, src)] = float(dt[on & (status.values["FaultSource"] == src)].sum())
    return {"episodes": rising_edges(on.astype(float)), "seconds": float(dt[on].sum()), "by_source": by}


def rising_edges(x: np.ndarray) -> int:
    on = x > 0.5
    return int(np.count_nonzero(on[1:] & ~on[:-1]) + (1 if on.size and on[0] else 0))


def actuator_switches(thr: Series, brk: Series, half_tick_s: float) -> tuple[int, int, int]:
    """(overlap ticks, changes between throttle, brake and neither, throttle/brake alternations) from the
    ECU's actuator frames. An alternation is a change of the actuator in use, coasting in between not
    counted: the chattering the buffer zone is there to prevent.

    Throttle and brake frames of one ECU tick leave a fraction of a millisecond apart: each
    throttle frame is paired with the brake frame nearest to it (same tick), not the one before.
    """
    thr_on = thr.values.get("ThrottleActive", np.zeros(0)) > 0.5
    brk_on = brk.nearest(thr.t_s, "BrakeActive", half_tick_s, default=0.0) > 0.5
    state = thr_on.astype(int) - brk_on.astype(int)
    active = state[state != 0]
    return (int(np.count_nonzero(thr_on & brk_on)), int(np.count_nonzero(state[1:] != state[:-1])),
            int(np.count_nonzero(active[1:] != active[:-1])))


def following_errors(truth: dict[str, np.ndarray], status: Series) -> tuple[np.ndarray, np.ndarray]:
    """Distance error (true gap minus the ECU's desired gap) and relative speed on the truth's time axis,
    NaN wherever the ECU was not following a target."""
    t, gap = truth["t_s"], truth["gap_m"]
    following = (status.at(t, "Mode", before=-1) == Mode.FOLLOW) & np.isfinite(gap)
    d_err = np.where(following, gap - status.at(t, "DesiredGap"), np.nan)
    v_rel = np.where(following, truth["lead_speed_mps"] - truth["ego_speed_mps"], np.nan)
    return d_err, v_rel


def _trace_kpis(status: Series, thr: Series, brk: Series, tick: dict) -> dict:
    """What the ECU's own frames tell, with or without ground truth."""
    overlap, switches, alternations = actuator_switches(thr, brk, 0.5e-3 * tick.get("period_nominal_ms", 10.0))
    return {
        "mode_switches": mode_switches(status),
        "actuator_overlap_ticks": overlap,
        "actuator_switches": switches,
        "actuator_alternations": alternations,
        "fcw_count": rising_edges(status.values.get("FCW", np.zeros(0))),
        "aeb_count": rising_edges(brk.values.get("EmergencyBrake", np.zeros(0))),
        "fault_count": fault_count(status),
        "faults": faults(status),
        "degraded": degraded(status),
    }


TRUTH_KEYS = ("duration_s", "collision", "min_gap_m", "min_ttc_s", "rms_distance_error_m",
              "max_abs_distance_error_m", "rms_rel_speed_mps", "following_s", "max_accel_mps2", "min_accel_mps2",
              "jerk_p95_mps3", "iso15622", "final_speed_mps")


def summarize(scenario: str, controller: str, truth: dict[str, np.ndarray], meta: dict,
              ser: dict[str, Series], frames_logged: int, tick: dict) -> dict:
    """KPIs of one run; ``ser`` is :func:`ecu_series` of its frames (decoded once, by the caller)."""
    t = truth["t_s"]
    t_end = float(t[-1]) if t.size else 0.0
    status, thr, brk = (ser[n].between(0.0, t_end) for n in ("ACC_STATUS", "ACC_THROTTLE", "ACC_BRAKE"))
    gap, v, lead_v, a = truth["gap_m"], truth["ego_speed_mps"], truth["lead_speed_mps"], truth["ego_accel_mps2"]

    closing = v - lead_v
    with np.errstate(invalid="ignore", divide="ignore"):
        ttc = np.where(np.isfinite(gap) & (closing > 0.01), gap / closing, np.inf)
    d_err, v_rel = following_errors(truth, status)
    following = np.isfinite(d_err)
    if following.any():
        rms_d = float(np.sqrt(np.mean(d_err[following] ** 2)))
        max_d = float(np.max(np.abs(d_err[following])))
        rms_v = float(np.sqrt(np.mean(v_rel[following] ** 2)))
    else:
        rms_d = max_d = rms_v = None
    jerk = np.abs(np.diff(a) / np.diff(t)) if t.size > 1 else np.zeros(1)

    mode = status.at(t, "Mode", before=-1)
    aeb = brk.at(t, "EmergencyBrake", before=0.0) > 0.5
    iso = iso15622.check(t, v, a, gap, lead_v, np.isin(mode, ENGAGED_MODES), mode == Mode.FOLLOW, aeb)

    return {
        "scenario": scenario,
        "controller": controller,
        "duration_s": t_end,
        "collision": bool(meta["collision"]),
        "min_gap_m": _finite_or_none(meta["min_gap_m"]),
        "min_ttc_s": _finite_or_none(float(ttc.min()) if ttc.size else math.inf),
        "rms_distance_error_m": rms_d,
        "max_abs_distance_error_m": max_d,
        "rms_rel_speed_mps": rms_v,
        "following_s": float(np.count_nonzero(following) * (t[1] - t[0])) if t.size > 1 else 0.0,
        "max_accel_mps2": float(a.max()),
        "min_accel_mps2": float(a.min()),
        "jerk_p95_mps3": float(np.percentile(jerk, 95)),
        **_trace_kpis(status, thr, brk, tick),
        "iso15622": iso,
        "final_speed_mps": float(v[-1]),
        "frames_logged": frames_logged,
        "tick": tick,
    }


def partial_summary(scenario: str, controller: str, ser: dict[str, Series], frames_logged: int,
                    tick: dict) -> dict:
    """A run without ground truth (the simulator died): what the trace alone tells; truth KPIs are None."""
    status, thr, brk = (ser[n] for n in ("ACC_STATUS", "ACC_THROTTLE", "ACC_BRAKE"))
    return {"scenario": scenario, "controller": controller, **dict.fromkeys(TRUTH_KEYS),
            **_trace_kpis(status, thr, brk, tick), "frames_logged": frames_logged, "tick": tick}


def human(s: dict) -> str:
    """A few lines for the terminal: the KPIs, every fault, and the run's timing."""
    def f(x, unit, fmt="{:.2f}"):
        return "n/a" if x is None else fmt.format(x) + " " + unit
    tk, iso = s.get("tick") or {}, s.get("iso15622")
    lines = []
    head = f"scenario {s['scenario']} ({s['controller']})"
    if s.get("duration_s") is not None:
        head += f", {s['duration_s']:.1f} s: " + ("COLLISION" if s["collision"] else "no collision")
    if s.get("complete") is False:
        head += f" [INCOMPLETE: {s.get('incomplete_reason')}]"
    lines.append(head)
    if s.get("duration_s") is not None:
        lines += [
            f"  min gap {f(s['min_gap_m'], 'm')}, min TTC {f(s['min_ttc_s'], 's')}",
            f"  following {s['following_s']:.1f} s: rms distance error {f(s['rms_distance_error_m'], 'm')}, "
            f"rms relative speed {f(s['rms_rel_speed_mps'], 'm/s')}",
            f"  accel {s['min_accel_mps2']:.2f}..{s['max_accel_mps2']:.2f} m/s^2, jerk p95 "
            f"{s['jerk_p95_mps3']:.2f} m/s^3, final speed {s['final_speed_mps']:.2f} m/s"]
    lines.append(f"  mode switches {s['mode_switches']}, actuator switches {s['actuator_switches']} "
                 f"({s.get('actuator_alternations', 'n/a')} throttle/brake alternations), "
                 f"throttle+brake overlap {s['actuator_overlap_ticks']} ticks, {s['frames_logged']} frames logged")
    if iso is not None:
        lines.append(
            f"  FCW {s['fcw_count']}x, AEB {s['aeb_count']}x; ISO 15622 (normal ACC): "
            f"decel {iso['max_decel_2s_mps2']:.2f} m/s^2 over 2 s ({'ok' if iso['decel_ok'] else 'EXCEEDED'}), "
            f"jerk {iso['max_jerk_1s_mps3']:.2f} m/s^3 over 1 s ({'ok' if iso['jerk_ok'] else 'EXCEEDED'}), "
            f"steady time gap {f(iso['min_steady_time_gap_s'], 's')} "
            f"({'ok' if iso['time_gap_ok'] else 'BELOW 0.8 s'})")
    faults_ = s.get("faults", [])
    lines.append(f"  ECU faults: {len(faults_) or 'none'}"
                 + (f"; inputs degraded {s['degraded']['episodes']}x for {s['degraded']['seconds']:.2f} s"
                    if s.get("degraded", {}).get("episodes") else ""))
    for x in faults_:
        until = f"until {x['end_s']:.2f} s" if x["end_s"] is not None else "to the end"
        mark = " (injected)" if x.get("injected") else ""
        lines.append(f"    t = {x['t_s']:.2f} s {until}: {x['reason']} from {x['source']}{mark}; {x['action']}")
    for x in s.get("actuator_fallbacks", []):
        mark = " (injected)" if x.get("injected") else ""
        lines.append(f"  actuator fallback at t = {x['t_s']:.2f} s ({x['reason']}){mark}: throttle to idle, "
                     f"ACC brake ramped out")
    took = s.get("driver_took_over")
    if took:
        lines.append(f"  the driver was told ACC is unavailable at t = {took['noticed_s']:.2f} s ({took['reason']}) "
                     f"and drove from t = {took['braking_from_s']:.2f} s")
    bus = s.get("bus")
    if bus:
        lines.append(f"  bus: load {100 * bus['load_mean']:.1f} % mean, {100 * bus['load_max_window']:.1f} % in the "
                     f"busiest {bus['window_s']:g} s at {bus['bitrate'] / 1000:g} kbit/s"
                     + (f", dropped {sum(bus['dropped'].values())} frames at full queues" if bus.get("dropped") else ""))
    if tk:
        lines.append(f"  ECU tick: period {tk['period_mean_ms']:.3f} ms, jitter p99 {tk['jitter_p99_ms']:.3f} ms, "
                     f"compute p99 {tk['compute_p99_ms']:.3f} ms, overruns {tk['overruns']}")
    return "\n".join(lines)
