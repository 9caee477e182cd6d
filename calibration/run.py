"""`acc-hil run` as a function: check every input, run (real time or SIL), write the results.

Everything the user gave is loaded and validated before a process starts or a
file is written, so bad input leaves nothing behind. Once a run has started,
its folder is never removed: on Ctrl-C, SIGTERM, a dead child or a lost bus the
trace and a ``summary.json`` marked incomplete (with the reason) are kept.

Exit status: 0 the run completed cleanly; 1 it completed but a collision, an
ECU fault or an actuator fallback occurred that the scenario did not inject, or
it could not complete (a child died, the bus went away); 2 bad input; 130 / 143
stopped by Ctrl-C / SIGTERM.
"""

from __future__ import annotations

import json
import re
import shutil
import sys
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import can

from acc_ecu.params import load_params
from acc_ecu.tick import DEFAULT_TICK_S
from calibration import launch
from calibration.inject import Injector
from calibration.sil import RunData, run_sil, write_trace
from calibration.summary import ecu_series, partial_summary, summarize
from dbc import Network
from dbc.bus import BusSpec
from embedded_bus.model import DEFAULT_BITRATE, trace_load
from hilbase.errors import UserError
from hilbase.usage import Usage, write_json
from vehicle_sim import scenario as scenarios
from vehicle_sim import truth as truth_file
from vehicle_sim.vehicle import load_vehicle

TRACE_FORMATS = ("blf", "asc", "log")
EXIT_OK, EXIT_FAILED = 0, 1  # bad input (2) is hilbase.cli's, for every command
EXIT_INTERRUPTED = {"SIGINT": 130, "SIGTERM": 143}
INJECTED_WITHIN_S = 1.0  # a fault beginning this soon after an injection ends is the injection's


@dataclass(frozen=True, kw_only=True)
class RunRequest:
    scenario: str = "lead-sinusoidal-noisy"
    tick_s: float = DEFAULT_TICK_S
    bus: BusSpec = BusSpec("embedded")
    out_dir: Path | None = None
    sil: bool = False
    controller: str | None = None
    params_path: str | None = None
    vehicle: str | None = None
    no_noise: bool = False
    trace_format: str = "blf"
    dbc_path: str | None = None
    plot: bool = True
    ecu_xcp: tuple[str, ...] = ()   # the ECU's XCP options (ids, secret file), as its command line takes them


@dataclass(frozen=True, kw_only=True)
class RunResult:
    summary: dict
    exit_status: int
    message: str | None  # the line for stderr when the run did not end cleanly


def folder_name(text: str) -> str:
    """A scenario name as one safe path component: a name is data, never a path."""
    safe = re.sub(r"\.{2,}", ".", re.sub(r"[^A-Za-z0-9._-]+", "_", text)).strip("._") or "scenario"
    return safe[:80]


def default_out_dir(scenario_name: str) -> Path:
    return Path("runs") / f"{time.strftime('%Y%m%d-%H%M%S')}-{folder_name(scenario_name)}"


def execute(req: RunRequest) -> RunResult:
    """Run and write trace, summary.json and report.png into the output folder."""
    sc = scenarios.load(req.scenario)
    if req.no_noise:
        sc = sc.without_noise()
    params = load_params(req.params_path, req.controller)
    vehicle = load_vehicle(req.vehicle or sc.vehicle)
    network = Network.load(req.dbc_path)
    if sc.faults and not req.sil:
        raise UserError(f"scenario '{sc.name}' injects faults ([[faults]]), which runs in SIL only: add --sil "
                        f"(in real time, inject with a node of your own on the bus)")
    for spec in sc.faults:
        spec.check(network.names)
    out = req.out_dir or default_out_dir(sc.name)
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"cannot create the output folder {out}: {e.strerror}") from None
    trace = out / f"trace.{req.trace_format}"
    if req.sil:
        data = run_sil(sc, params, vehicle, req.tick_s, network,
                       injector=Injector(network, sc.faults) if sc.faults else None)
        write_trace(data.frames, trace)
        interrupted = None if data.complete else "SIGINT"
    else:
        run = launch.RealtimeRun(launch.RealtimeConfig(
            bus=req.bus, scenario=scenario_arg(req.scenario), out_dir=out, trace_path=trace, tick_s=req.tick_s,
            duration_s=sc.duration_s, params_path=req.params_path, controller=req.controller, vehicle=req.vehicle,
            no_noise=req.no_noise, dbc_path=req.dbc_path, ecu_args=req.ecu_xcp), network, on_ecu_ready=_announce)
        try:
            run.open()
        except UserError:
            if created:  # nothing ran: bad input (the bus is not there), no folder
                shutil.rmtree(out, ignore_errors=True)
            raise
        usage = Usage()
        outcome = run.run()
        data = _realtime_data(outcome, trace, usage)
        interrupted = outcome.interrupted
    return _finish(req, sc, params.controller, network, data, out, interrupted)


def _announce(spec: BusSpec) -> None:
    """Where another tool attaches once the ECU runs (acc-hil xcp, acc-hil monitor, python-can tools)."""
    print(f"bus: {' '.join(spec.args())}  (attach with e.g. acc-hil monitor {' '.join(spec.args())})",
          file=sys.stderr, flush=True)


def scenario_arg(name: str) -> str:
    return name if name in scenarios.builtin_names() else str(Path(name).resolve())


def _realtime_data(outcome: launch.Outcome, trace: Path, usage: Usage) -> RunData:
    files = outcome.files
    stats = {k: json.loads(files[k].read_text()) for k in ("ecu_stats", "sim_stats", "bus_stats") if k in files}
    try:
        truth, meta = truth_file.load(files["truth"]) if "truth" in files else ({}, {})
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):  # cut short: the trace tells the rest
        truth, meta = {}, {}
    frames = _read_trace(trace)
    tick = stats.get("ecu_stats", {}).get("tick")
    processes = {"acc-hil": usage.summary(),
                 **{k.removesuffix("_stats"): s["usage"] for k, s in stats.items() if s.get("usage")}}
    supervision = {"ecu": stats.get("ecu_stats", {}).get("supervision"),
                   "sim": stats.get("sim_stats", {}).get("supervision"), "processes": processes}
    bus = stats.get("bus_stats", {}).get("bus")
    if outcome.node_stats is not None:  # what this process's connection saw of every frame on the bus
        node = outcome.node_stats
        bus = {**(bus or {}), "relay_ms": node["relay_ms"], "delivery_ms": node["delivery_ms"],
               "max_gap_ms": node["gaps"]["max_gap_ms"], "relay_histogram": node["relay"],
               "relay_largest": node["relay_largest"],
               "queue_delay_ms": stats.get("bus_stats", {}).get("queue_delay")}
    reason = outcome.reason
    if reason is None and not stats.get("sim_stats", {}).get("finished", False):
        reason = "the simulator stopped before the scenario's end"
    supervision["failed_at_epoch_s"] = outcome.reason_epoch_s
    return RunData(truth, meta, frames, tick or {}, usage.summary()["wall_s"], bus, supervision, reason is None,
                   reason)


def _read_trace(path: Path) -> list[can.Message]:
    """The trace as far as it is readable (a run killed mid-way leaves a file without its end)."""
    frames: list[can.Message] = []
    if not path.exists():
        return frames
    try:
        with can.LogReader(str(path)) as reader:
            for m in reader:
                frames.append(m)
    except Exception:  # a truncated last container or line: keep what came before it
        pass
    return frames


def _finish(req: RunRequest, sc, controller: str, network: Network, data: RunData, out: Path,
            interrupted: str | None) -> RunResult:
    mode = "sil" if req.sil else "real-time"
    t0 = data.truth_meta.get("t0_epoch")
    series = ecu_series(data.frames, network, t0 if t0 is not None else _first_stamp(data.frames))
    if data.truth:
        summary = summarize(sc.name, controller, data.truth, data.truth_meta, series, len(data.frames), data.tick)
    else:
        summary = partial_summary(sc.name, controller, series, len(data.frames), data.tick)
    bus = data.bus if data.bus and "load_mean" in data.bus else {
        **trace_load(data.frames, req.bus.bitrate or DEFAULT_BITRATE), **(data.bus or {})}
    sim = (data.supervision or {}).get("sim") or {}
    summary["actuator_fallbacks"] = [{"t_s": e["t_s"], "reason": e["reason"]}
                                     for e in (sim.get("actuators") or {}).get("fallbacks", []) if e["fallback"]]
    summary["driver_took_over"] = sim.get("takeover")
    for f in summary["faults"] + summary["actuator_fallbacks"]:
        f["injected"] = any(spec.at_s - 1e-9 <= f["t_s"] <= spec.end_s + INJECTED_WITHIN_S for spec in sc.faults)
    summary.update(mode=mode, wall_s=data.wall_s, out_dir=str(out), complete=data.complete,
                   incomplete_reason=data.incomplete_reason, bus=bus, supervision=data.supervision)
    if req.plot and data.truth:
        from calibration import report  # matplotlib (half a second) only for a run that plots
        report.plot_run(out / "report.png", f"{sc.name} — {controller} ({mode})", data.truth, series)
    write_json(out / "summary.json", summary)
    return _verdict(summary, interrupted)


def _first_stamp(frames: list[can.Message]) -> float:
    return frames[0].timestamp if frames else 0.0


def _verdict(summary: dict, interrupted: str | None) -> RunResult:
    out = summary["out_dir"]
    if interrupted is not None:
        t = summary.get("duration_s")
        at = f" at t = {t:.1f} s" if t is not None else ""
        return RunResult(summary=summary, exit_status=EXIT_INTERRUPTED.get(interrupted, 130),
                         message=f"interrupted{at}; partial results in {out}")
    if not summary["complete"]:
        return RunResult(summary=summary, exit_status=EXIT_FAILED,
                         message=f"error: {summary['incomplete_reason']}; partial results in {out}")
    problems = []
    if summary.get("collision"):
        problems.append("collision")
    uninjected = [f for f in summary.get("faults", []) if not f.get("injected", False)]
    if uninjected:
        f = uninjected[0]
        problems.append(f"{len(uninjected)} ECU fault(s), the first at t = {f['t_s']:.2f} s: {f['reason']} "
                        f"from {f['source']}")
    fallbacks = [f for f in summary.get("actuator_fallbacks", []) if not f.get("injected", False)]
    if fallbacks:
        problems.append(f"{len(fallbacks)} actuator fallback(s), the first at t = {fallbacks[0]['t_s']:.2f} s "
                        f"({fallbacks[0]['reason']})")
    if problems:
        return RunResult(summary=summary, exit_status=EXIT_FAILED, message="failed: " + "; ".join(problems))
    return RunResult(summary=summary, exit_status=EXIT_OK, message=None)
