"""`acc-hil run` as a function: check every input, run (real time or SIL), write the results.

Everything the user gave is loaded and validated before a process starts or a
file is written, so bad input leaves nothing behind.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import can

from acc_ecu.params import load_params
from calibration import launch, report
from calibration.sil import RunData, run_sil, write_trace
from calibration.summary import ecu_series, summarize
from dbc import Network
from dbc.bus import BusSpec
from hilbase.errors import UserError
from vehicle_sim import scenario as scenarios
from vehicle_sim import truth as truth_file
from vehicle_sim.vehicle import load_vehicle

TRACE_FORMATS = ("blf", "asc", "log")


@dataclass(frozen=True)
class RunRequest:
    scenario: str = "lead-sinusoidal-noisy"
    tick_ms: int = 10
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


def default_out_dir(scenario_name: str) -> Path:
    return Path("runs") / f"{time.strftime('%Y%m%d-%H%M%S')}-{scenario_name}"


def execute(req: RunRequest) -> dict:
    """Run and write trace, summary.json and report.png into the output folder; return the summary.

    If anything fails after the folder was created, the folder is removed again.
    """
    sc = scenarios.load(req.scenario)
    if req.no_noise:
        sc = sc.without_noise()
    params = load_params(req.params_path, req.controller)
    vehicle = load_vehicle(req.vehicle or sc.vehicle)
    network = Network.load(req.dbc_path)
    out = req.out_dir or default_out_dir(sc.name)
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"cannot create the output folder {out}: {e.strerror}") from None
    try:
        data = _run_sil(req, sc, params, vehicle, network, out) if req.sil else _run_realtime(req, sc, out)
        series = ecu_series(data.frames, network, data.truth_meta["t0_epoch"])
        summary = summarize(sc.name, params.controller, data.truth, data.truth_meta, series, len(data.frames),
                            data.tick)
        summary.update(mode="sil" if req.sil else "real-time", wall_s=data.wall_s, out_dir=str(out))
        if req.plot:
            report.plot_run(out / "report.png", f"{sc.name} — {params.controller} ({summary['mode']})",
                            data.truth, series)
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
    except BaseException as e:
        if created:
            shutil.rmtree(out, ignore_errors=True)
        if isinstance(e, OSError):
            raise UserError(f"writing the results into {out} failed: {e}") from None
        raise
    return summary


def _trace_path(req: RunRequest, out: Path) -> Path:
    return out / f"trace.{req.trace_format}"


def _run_sil(req: RunRequest, sc, params, vehicle, network: Network, out: Path) -> RunData:
    data = run_sil(sc, params, vehicle, req.tick_ms / 1000.0, network)
    write_trace(data.frames, _trace_path(req, out))
    return data


def _run_realtime(req: RunRequest, sc, out: Path) -> RunData:
    builtin = req.scenario in scenarios.builtin_names()
    scenario_arg = req.scenario if builtin else str(Path(req.scenario).resolve())
    trace = _trace_path(req, out)
    t0 = time.perf_counter()
    paths = launch.run_realtime(req.bus, scenario_arg, out, trace, req.tick_ms, req.params_path,
                                req.controller, req.vehicle, req.no_noise, req.dbc_path, sc.duration_s)
    for p in paths.values():
        if not p.exists():
            raise UserError(f"the run ended without {p.name}; see the logs in {out}")
    arrays, meta = truth_file.load(paths["truth"])
    tick = json.loads(paths["ecu_stats"].read_text())
    tick["clock"] = "wall"
    with can.LogReader(str(trace)) as reader:
        frames = list(reader)
    return RunData(arrays, meta, frames, tick, time.perf_counter() - t0)
