"""`acc-hil faults`: a fault-injection campaign in SIL, deterministic, every case judged on ground truth.

Per frame id, every kind of :data:`vehicle_sim.scenario.FAULT_FRAME_KINDS`; then a
babbling node, the ECU falling silent and the sensors falling silent
(:mod:`calibration.inject`). Each case states the reaction it expects
(:func:`expectation`): who must notice (the ECU, the actuator interface, the
HMI) or that the fault is to be tolerated, and is judged on

- **detected**: the expected receiver noticed, and when;
- **safe state**: when the ECU had closed the throttle and handed over (or the
  actuators fell back, or the driver was told);
- **outcome** on ground truth: collision, smallest gap from the fault on, with
  the driver taking over as a driver does (:class:`vehicle_sim.driver.TakeOver`).

A case passes if it is safe, detected where detection is expected, and free
of a fault where the fault is to be tolerated. Frozen data with a moving
counter can only be seen once it contradicts something; such a case requires
detection only when the frozen value departs from the live one by more than
the plausibility check's threshold for longer than its debounce (measured on
the sender's original frames, which the injector keeps).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from acc_ecu.node import INPUT_SOURCES, EcuNode
from acc_ecu.params import EcuParams
from acc_ecu.signals import FaultReason, Mode
from calibration.executor import cpu_workers, executor, run_all
from calibration.inject import Injector
from calibration.sil import lockstep
from dbc import Network
from dbc.e2e import SupervisionParams, timeout_s
from embedded_bus.model import BusModel
from hilbase.errors import UserError
from hilbase.usage import write_json
from vehicle_sim import scenario as scenarios
from vehicle_sim.node import SimNode
from vehicle_sim.scenario import FAULT_FRAME_KINDS, FaultSpec
from vehicle_sim.vehicle import VehicleParams

DEFAULT_AT_S = 10.0
WINDOW_S = {"delay": 2.0, "bad-crc": 1.0, "frozen": 1.0, "frozen-data": 3.0, "out-of-range": 1.0,
            "second-sender": 2.0, "babble": 1.0}
RECOVERY_LIMIT_S = 0.1  # after a flood, the bus is back to normal within this


@dataclass(frozen=True, kw_only=True)
class Expect:
    """The reaction a case expects."""

    detector: str                   # who must notice: "ecu", "actuators", "hmi", or "none"
    sources: tuple[str, ...] = ()   # for "ecu": the FaultSource names a fault may name (empty: any)
    required: bool = True           # detection expected (False: tolerated, or not detectable)
    fault_allowed: bool = True      # False: the fault is to be tolerated, a FAULT (or fallback) is a false alarm
    reaction: str = ""


def cases(network: Network, at_s: float = DEFAULT_AT_S, ecu: SupervisionParams = SupervisionParams(),
          actuators: SupervisionParams = SupervisionParams()) -> list[FaultSpec]:
    """The campaign's cases: every frame kind on every frame id, then the bus-wide ones. A burst is two
    frames longer than its receiver's timeout lets pass (the ECU's ``ecu``, or the car's ``actuators``)."""
    out = []
    for name in network.names:
        cycle = network.cycle_time_s(name)
        receiver = ecu if name in INPUT_SOURCES else actuators
        burst = math.ceil(timeout_s(cycle, receiver) / cycle - 1e-9) + 2
        for kind in FAULT_FRAME_KINDS:
            out.append(FaultSpec(kind=kind, frame=name, at_s=at_s, duration_s=WINDOW_S.get(kind, 1.0), frames=burst))
    out += [FaultSpec(kind="babble", at_s=at_s, duration_s=WINDOW_S["babble"]),
            FaultSpec(kind="ecu-silent", at_s=at_s), FaultSpec(kind="sensors-silent", at_s=at_s)]
    return out


def expectation(spec: FaultSpec) -> Expect:
    """What should happen for ``spec``; see the module docstring."""
    kind, frame = spec.kind, spec.frame
    if kind == "babble":
        return Expect(detector="ecu", reaction="lower ids starved while it babbles: ECU inputs lost (FAULT), "
                                               f"actuators fall back; the bus normal within "
                                               f"{RECOVERY_LIMIT_S * 1e3:.0f} ms of its end")
    if kind == "ecu-silent":
        return Expect(detector="actuators", reaction="actuator fallback within 3 cycles (idle, brake ramped out); "
                                                     "the HMI shows ACC unavailable; the driver takes over")
    if kind == "sensors-silent":
        return Expect(detector="ecu", sources=("RADAR", "CAMERA"), reaction="radar lost: FAULT, take-over request")
    side, sources = _side(frame)
    if kind in ("drop-one", "delay"):
        what = "one frame lost" if kind == "drop-one" else "frames a cycle late"
        return Expect(detector=side, sources=sources, required=False, fault_allowed=False,
                      reaction=f"{what}: tolerated (degraded at most), no fault")
    if kind == "frozen-data":
        if frame in ("VEHICLE_STATE", "WHEEL_SPEEDS"):
            return Expect(detector="ecu", sources=("VEHICLE_STATE", "WHEEL_SPEEDS"),
                          reaction="implausible once the frozen speed departs from the other speed source")
        if frame.startswith(("RADAR", "CAMERA")):
            return Expect(detector="ecu", sources=sources,
                          reaction="implausible if it froze a moving object (its report stands still)")
        if frame == "ACC_BRAKE":
            return Expect(detector="ecu", sources=("ACTUATORS",),
                          reaction="the ECU sees the brake not follow its request: implausible, take-over")
        return Expect(detector="none", required=False,
                      reaction="not detectable (a frozen value is a valid value); the outcome must stay safe")
    verb = {"drop-burst": "a burst lost", "lost": "lost for good", "bad-crc": "CRC errors",
            "frozen": "a frozen sender", "out-of-range": "values beyond the DBC",
            "second-sender": "a second sender"}[kind]
    if side == "ecu":
        return Expect(detector="ecu", sources=sources, reaction=f"{verb}: FAULT from {sources[0]}, take-over request")
    if side == "actuators":
        extra = "; the ECU sees its id from another node" if kind == "second-sender" else ""
        return Expect(detector="actuators", reaction=f"{verb}: actuator fallback (idle, brake ramped out){extra}")
    return Expect(detector="hmi", reaction=f"{verb}: the HMI shows ACC unavailable; the driver takes over")


def _side(frame: str) -> tuple[str, tuple[str, ...]]:
    if frame in INPUT_SOURCES:
        return "ecu", (INPUT_SOURCES[frame].name,)
    return ("actuators" if frame in ("ACC_THROTTLE", "ACC_BRAKE") else "hmi"), ()


def _first(times: list[float], at_s: float) -> float | None:
    later = [t for t in times if t >= at_s - 1e-9]
    return min(later) if later else None


def _required(spec: FaultSpec, injector: Injector, network: Network, params: EcuParams) -> bool:
    """For frozen data: did the frozen value depart far enough, for long enough, to be seen?"""
    originals = injector.originals(spec)
    if not originals:
        return False
    frozen = network.decode(originals[0][1]).signals
    live = [(t, network.decode(m).signals) for t, m in originals]
    pp = params.plausibility
    if spec.frame in ("VEHICLE_STATE", "WHEEL_SPEEDS"):
        def speed(s):
            return s["EgoSpeed"] if "EgoSpeed" in s else np.mean([s[k] for k in s if k.startswith("WheelSpeed")])
        v0 = speed(frozen)
        apart = [(t, abs(speed(s) - v0) > pp.speed_tolerance_mps + 0.05 * abs(v0)) for t, s in live]
        return _sustained(apart, pp.speed_debounce_s)
    if spec.frame.startswith(("RADAR", "CAMERA")):
        rate = frozen.get("RangeRate", frozen.get("RelSpeed", 0.0))
        return bool(frozen["Valid"]) and abs(rate) >= pp.object_min_rate_mps \
            and len(live) >= pp.object_frozen_frames
    if spec.frame == "ACC_BRAKE":
        def bar(s):
            return s["BrakePressure"] if s["BrakeActive"] else 0.0
        b0 = bar(frozen)
        apart = [(t, bar(s) >= pp.brake_min_bar and b0 < pp.brake_response_share * bar(s)) for t, s in live]
        return _sustained(apart, pp.brake_response_s + 0.3)  # plus the brake's own lag
    return False


def _sustained(flags: list[tuple[float, bool]], for_s: float) -> bool:
    start = None
    for t, on in flags:
        if on:
            start = t if start is None else start
            if t - start > for_s:
                return True
        else:
            start = None
    return False


def run_case(spec: FaultSpec, scenario: str, params: EcuParams, vehicle: VehicleParams, tick_s: float,
             seed: int | None, network: Network) -> dict:
    """One SIL run of ``scenario`` with ``spec`` injected; the case's record (see the module docstring)."""
    sc = scenarios.load(scenario)
    if seed is not None:
        sc = dataclasses.replace(sc, seed=seed)
    expect = expectation(spec)
    injector = Injector(network, (spec,))
    ecu, sim = EcuNode(network, params, tick_s), SimNode(network, sc, vehicle)
    frames, _ = lockstep(ecu, sim, tick_s, 0.0, BusModel(), injector)
    truth, meta = sim.truth()
    at = spec.at_s
    faults = [v for v in ecu.verdicts if v.t_s >= at - 1e-9 and v.fault is not FaultReason.NONE]
    fault_t = _first([v.t_s for v in faults], at)
    fallback_t = _first([e.t_s for e in sim.actuators.events if e.fallback], at)
    hmi_t = _first([t.t_s for t in sim.hmi.monitor.transitions if t.validity.name == "INVALID"], at)
    if expect.detector == "ecu":
        hits = [v.t_s for v in faults if not expect.sources or v.source.name in expect.sources]
        detect_t = _first(hits, at)
    elif expect.detector == "actuators":
        detect_t = fallback_t
    elif expect.detector == "hmi":
        detect_t = hmi_t
    else:
        detect_t = None
    required = expect.required
    if spec.kind == "frozen-data" and expect.detector != "none":
        required = _required(spec, injector, network, params)
    noticed = _noticed(spec, ecu, sim, at)
    # The car is safe once the ECU has handed over (FAULT, throttle off) or the actuators have fallen back,
    # whichever came first; a lost ACC_STATUS leaves control as it was, and the driver is told.
    safe = [t for t in (_safe_state(frames, network, fault_t), fallback_t) if t is not None]
    safe_t = min(safe) if safe else (hmi_t if expect.detector == "hmi" else None)
    gap = truth["gap_m"][truth["t_s"] >= at]
    finite = gap[np.isfinite(gap)]
    record = {
        "scenario": sc.name, "case": spec.label, "kind": spec.kind, "frame": spec.frame, "at_s": at,
        "expected": expect.reaction, "detector": expect.detector, "detection_required": required,
        "detected": detect_t is not None, "noticed": noticed,
        "time_to_detect_s": None if detect_t is None else detect_t - at,
        "time_to_safe_state_s": None if safe_t is None else safe_t - at,
        "ecu_fault": None if not faults else f"{faults[0].fault.name} from {faults[0].source.name}",
        "actuator_fallback_s": None if fallback_t is None else fallback_t - at,
        "driver_took_over_s": None if sim.takeover.noticed_s is None else sim.takeover.noticed_s - at,
        "collision": bool(meta["collision"]),
        "min_gap_m": float(finite.min()) if finite.size else None,
        "id_conflicts_at_ecu": ecu.id_conflicts,
    }
    if spec.kind == "babble":
        record["bus_recovery_s"] = _recovery(frames, network, spec.end_s)
    record["verdict"] = _verdict(record, expect)
    return record


def _noticed(spec: FaultSpec, ecu: EcuNode, sim: SimNode, at: float) -> bool:
    """Did the receiver see anything at all (an E2E event, a degraded input), detection expected or not?"""
    if spec.frame in ecu.monitors:
        m = ecu.monitors[spec.frame]
        return any(c.name != "OK" for c in m.counts) or any(t.t_s >= at for t in m.transitions[1:])
    if spec.frame in sim.actuators.monitors:
        return any(c.name != "OK" for c in sim.actuators.monitors[spec.frame].counts)
    if spec.frame == "ACC_STATUS":
        return any(c.name != "OK" for c in sim.hmi.monitor.counts)
    return True


def _safe_state(frames, network: Network, fault_t: float | None) -> float | None:
    """First time from the fault on at which the ECU's frames say: FAULT, throttle off."""
    if fault_t is None:
        return None
    thr_id, status_id = network.frame_id("ACC_THROTTLE"), network.frame_id("ACC_STATUS")
    throttle_off = mode_fault = None
    for m in frames:
        if m.timestamp < fault_t - 1e-9 or m.arbitration_id not in (thr_id, status_id):
            continue
        dec = network.decode(m)
        if dec is None or not dec.ok:
            continue
        if m.arbitration_id == thr_id and throttle_off is None and not dec.signals["ThrottleActive"]:
            throttle_off = m.timestamp
        if m.arbitration_id == status_id and mode_fault is None and dec.signals["Mode"] == Mode.FAULT:
            mode_fault = m.timestamp
        if throttle_off is not None and mode_fault is not None:
            return max(throttle_off, mode_fault)
    return None


def _recovery(frames, network: Network, end_s: float) -> float | None:
    """After a flood: how long until VEHICLE_STATE leaves on time again (within 1 ms of its 10 ms slot)."""
    vs = network.frame_id("VEHICLE_STATE")
    cycle = network.cycle_time_s("VEHICLE_STATE")
    for m in frames:
        if m.arbitration_id == vs and m.timestamp >= end_s:
            late = m.timestamp - math.floor(m.timestamp / cycle + 1e-6) * cycle
            if late < 1e-3:
                return m.timestamp - end_s
    return None


def _verdict(r: dict, expect: Expect) -> str:
    if r["collision"]:
        return "unsafe"
    if r["detection_required"] and not r["detected"]:
        return "undetected"
    if not expect.fault_allowed:
        side_fired = r["ecu_fault"] if expect.detector == "ecu" else r["actuator_fallback_s"]
        if side_fired is not None or (expect.detector == "hmi" and r["driver_took_over_s"] is not None):
            return "false alarm"
    if r.get("bus_recovery_s") is not None and r["bus_recovery_s"] > RECOVERY_LIMIT_S:
        return "slow recovery"
    if r.get("kind") == "babble" and r.get("bus_recovery_s") is None:
        return "slow recovery"
    return "pass"


# -- the campaign: many cases, in parallel, with progress and Ctrl-C -----------------------------------------

_NETWORK: Network | None = None


def _worker_init(dbc_path: str | None) -> None:
    global _NETWORK
    _NETWORK = Network.load(dbc_path)


def _worker(args) -> dict:
    spec, scenario, params, vehicle, tick_s, seed = args
    return run_case(spec, scenario, params, vehicle, tick_s, seed, _NETWORK)


@dataclass(frozen=True, kw_only=True)
class Campaign:
    scenarios: tuple[str, ...]
    params: EcuParams
    vehicle: VehicleParams
    tick_s: float
    at_s: float = DEFAULT_AT_S
    seed: int | None = None
    workers: int = 0           # 0: one per CPU
    dbc_path: str | None = None
    only: tuple[str, ...] = ()  # case labels (or kinds) to keep; empty: all


def plan(c: Campaign, network: Network) -> list[tuple]:
    """Every (spec, scenario, ...) to run, checked before anything runs."""
    jobs = []
    for name in c.scenarios:
        sc = scenarios.load(name)
        if not 0.0 < c.at_s < sc.duration_s:
            raise UserError(f"--at {c.at_s:g} s is outside scenario '{sc.name}' (0..{sc.duration_s:g} s)")
        for spec in cases(network, c.at_s, c.params.supervision, c.vehicle.actuators.supervision):
            if c.only and spec.label not in c.only and spec.kind not in c.only and (spec.frame or "") not in c.only:
                continue
            jobs.append((spec, name, c.params, c.vehicle, c.tick_s, c.seed))
    if not jobs:
        raise UserError(f"no case matches {', '.join(c.only)}; cases are FRAME/KIND (e.g. VEHICLE_STATE/lost), "
                        f"a kind, a frame, or babble, ecu-silent, sensors-silent")
    return jobs


def run_campaign(c: Campaign, jobs: list[tuple], progress=None) -> tuple[list[dict], bool]:
    """Run every job of :func:`plan`; return the records in plan order and whether all ran (False after
    Ctrl-C)."""
    with executor(c.workers, _worker_init, (c.dbc_path,)) as pool:
        results, done = run_all(pool, _worker, jobs, None if progress is None else lambda n: progress(n, len(jobs)))
    return [results[k] for k in sorted(results)], done


def failures(records: list[dict]) -> list[dict]:
    return [r for r in records if r["verdict"] != "pass"]


def _fmt(x, unit="s", scale=1.0) -> str:
    return "" if x is None else f"{x * scale:.3f} {unit}".strip()


def markdown(records: list[dict]) -> str:
    head = ("| scenario | case | expected | detected | t detect | t safe | outcome | verdict |\n"
            "|---|---|---|---|---:|---:|---|---|\n")
    rows = []
    for r in records:
        det = "yes" if r["detected"] else ("not required" if not r["detection_required"] else "NO")
        outcome = "COLLISION" if r["collision"] else f"min gap {_fmt(r['min_gap_m'], 'm')}"
        rows.append(f"| {r['scenario']} | {r['case']} | {r['expected']} | {det} | {_fmt(r['time_to_detect_s'])} | "
                    f"{_fmt(r['time_to_safe_state_s'])} | {outcome} | {r['verdict']} |")
    return head + "\n".join(rows) + "\n"


def html(records: list[dict], meta: dict) -> str:
    """One self-contained page: the summary and the whole table, failures first."""
    import html as h
    colour = {"pass": "#e6f4ea", "unsafe": "#f8d7da", "undetected": "#fde2c8", "false alarm": "#fff3cd",
              "slow recovery": "#fff3cd"}
    rows = sorted(records, key=lambda r: (r["verdict"] == "pass", r["scenario"], r["case"]))
    cells = "\n".join(
        f"<tr style='background:{colour.get(r['verdict'], '#fff')}'><td>{h.escape(r['scenario'])}</td>"
        f"<td>{h.escape(r['case'])}</td><td>{h.escape(r['expected'])}</td>"
        f"<td>{'yes' if r['detected'] else ('n/r' if not r['detection_required'] else 'NO')}</td>"
        f"<td>{_fmt(r['time_to_detect_s'])}</td><td>{_fmt(r['time_to_safe_state_s'])}</td>"
        f"<td>{'COLLISION' if r['collision'] else _fmt(r['min_gap_m'], 'm')}</td>"
        f"<td>{h.escape(r['ecu_fault'] or '')}</td><td><b>{r['verdict']}</b></td></tr>" for r in rows)
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>acc-hil fault campaign</title>
<style>body{{font-family:sans-serif;margin:2em}}table{{border-collapse:collapse;font-size:13px}}
td,th{{border:1px solid #ccc;padding:3px 6px;text-align:left}}</style></head><body>
<h1>Fault-injection campaign</h1>
<p>{meta['cases']} cases over {len(meta['scenarios'])} scenario(s), fault at t = {meta['at_s']:g} s,
{meta['wall_s']:.0f} s wall on {meta['workers']} worker(s): <b>{meta['passed']} pass</b>,
{meta['cases'] - meta['passed']} not{'' if meta['complete'] else ' (INCOMPLETE: interrupted)'}.</p>
<table><tr><th>scenario</th><th>case</th><th>expected reaction</th><th>detected</th><th>t detect</th>
<th>t safe state</th><th>outcome</th><th>ECU fault</th><th>verdict</th></tr>
{cells}
</table></body></html>
"""


def write(out: Path, records: list[dict], meta: dict) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    files = [out / "faults.json", out / "faults.md", out / "faults.html"]
    write_json(files[0], {**meta, "cases": records})
    files[1].write_text(f"# Fault campaign\n\n{meta['cases']} cases, {meta['passed']} pass, "
                        f"{meta['wall_s']:.0f} s wall\n\n" + markdown(records))
    files[2].write_text(html(records, meta))
    return files


def campaign_meta(c: Campaign, records: list[dict], complete: bool, wall_s: float) -> dict:
    return {"scenarios": list(c.scenarios), "at_s": c.at_s, "seed": c.seed, "cases": len(records),
            "passed": sum(r["verdict"] == "pass" for r in records), "complete": complete, "wall_s": wall_s,
            "workers": cpu_workers(c.workers), "generated": time.strftime("%Y-%m-%d %H:%M:%S")}


def table_json(records: list[dict], meta: dict) -> str:
    return json.dumps({**meta, "cases": records}, indent=2)
