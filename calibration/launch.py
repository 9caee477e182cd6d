"""A real-time run: bus server, ECU and simulator as separate OS processes.

This process only watches: it logs every frame from its own bus connection,
waits for the ECU's first status frame before starting the simulator (so the
driver's t = 0 Set press is not lost), and stops every child on the way out,
Ctrl-C included.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import can

from dbc import Network
from dbc.bus import BusSpec, open_bus
from hilbase.errors import UserError

READY_TIMEOUT_S = 15.0


class _Watch(can.Listener):
    """Notices the ECU's first status frame, and a receive error (the bus went away)."""

    def __init__(self, frame_id: int):
        self.frame_id, self.seen = frame_id, threading.Event()
        self.error: Exception | None = None

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id == self.frame_id:
            self.seen.set()

    def on_error(self, exc: Exception) -> None:
        self.error = exc


def _python(module: str, *args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", module, *args], **kw)


def _stop(proc: subprocess.Popen | None, sig=signal.SIGINT, timeout_s: float = 5.0) -> None:
    if proc is None or proc.poll() is not None:
        return
    proc.send_signal(sig)
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _close(bus: can.BusABC) -> None:
    """Shut our bus connection down even if the server is already gone (Ctrl-C reaches it too)."""
    try:
        bus.shutdown()
    except OSError:
        # python-can-remote's shutdown fails on a dead socket; finish python-can's own part of it
        # so the bus is not shut down again (and fails again) when it is garbage-collected.
        can.BusABC.shutdown(bus)


def _child_error(log: Path, proc: subprocess.Popen, what: str) -> UserError:
    """The child's own one-line error if it printed one, else its last line, else its exit code."""
    err = log.read_text(errors="replace").strip().splitlines() if log.exists() else []
    line = next((l for l in reversed(err) if l.startswith("error:")), err[-1] if err else f"exit {proc.returncode}")
    return UserError(f"{what} stopped: {line.removeprefix('error: ')}")


def start_embedded_bus(log: Path, host: str = "127.0.0.1") -> tuple[subprocess.Popen, BusSpec]:
    """Start `acc-hil bus` on a free port; return the process and the spec clients use."""
    with log.open("wb") as err:
        proc = _python("calibration", "bus", "--host", host, "--port", "0", stdout=subprocess.PIPE, stderr=err)
    line = proc.stdout.readline().decode().strip()  # its only line on stdout: the channel URL
    if not line.startswith("ws://"):
        _stop(proc)
        raise _child_error(log, proc, "embedded bus")
    return proc, BusSpec("remote", line)


def _start(module: str, args: list[str], log: Path) -> subprocess.Popen:
    """A child whose stderr goes to a log file (a pipe nobody reads could fill and block it)."""
    with log.open("wb") as err:
        return _python(module, *args, stdout=subprocess.DEVNULL, stderr=err)


def run_realtime(spec: BusSpec, scenario: str, out_dir: Path, trace_path: Path, tick_ms: int,
                 params_path: str | None, controller: str | None, vehicle: str | None, no_noise: bool,
                 dbc_path: str | None, duration_s: float) -> dict:
    """Run once; return paths of what the children wrote. Raises UserError if any part fails."""
    network = Network.load(dbc_path)
    bus_proc = ecu = sim = None
    bus = notifier = logger = None
    try:
        if spec.embedded:
            bus_proc, spec = start_embedded_bus(out_dir / "bus.log")
        bus = open_bus(spec)
        logger = can.Logger(str(trace_path))
        watch = _Watch(network.frame_id("ACC_STATUS"))
        notifier = can.Notifier(bus, [logger, watch], timeout=0.1)
        common = [*spec.args(), *(["--dbc", dbc_path] if dbc_path else [])]
        ecu_args = [*common, "--tick-ms", str(tick_ms), "--stats-out", str(out_dir / "ecu_stats.json")]
        ecu_args += ["--params", params_path] if params_path else []
        ecu_args += ["--controller", controller] if controller else []
        ecu_log, sim_log = out_dir / "ecu.log", out_dir / "sim.log"
        ecu = _start("acc_ecu", ecu_args, ecu_log)
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not watch.seen.wait(0.05):
            if ecu.poll() is not None:
                raise _child_error(ecu_log, ecu, "ECU")
            if time.monotonic() > deadline:
                raise UserError(f"the ECU sent no ACC_STATUS frame within {READY_TIMEOUT_S:.0f} s on {spec.describe()}")
        sim_args = [*common, "--scenario", scenario, "--truth-out", str(out_dir / "truth.npz")]
        sim_args += ["--vehicle", vehicle] if vehicle else []
        sim_args += ["--no-noise"] if no_noise else []
        sim = _start("vehicle_sim", sim_args, sim_log)
        try:
            sim.wait(duration_s + 30.0)
        except subprocess.TimeoutExpired:
            raise UserError(f"the simulator did not finish within {duration_s + 30.0:.0f} s") from None
        if sim.returncode != 0:
            raise _child_error(sim_log, sim, "simulator")
        if watch.error is not None:
            raise UserError(f"lost the bus ({spec.describe()}) during the run: {watch.error}")
        time.sleep(0.05)  # let the last frames reach the logger
        _stop(ecu)
        if ecu.returncode not in (0, -signal.SIGINT):
            raise _child_error(ecu_log, ecu, "ECU")
    finally:
        for p in (sim, ecu):
            _stop(p)
        if notifier is not None:
            notifier.stop()  # also stops (closes) its listeners, the logger among them
        elif logger is not None:
            logger.stop()
        if bus is not None:
            _close(bus)
        _stop(bus_proc, signal.SIGTERM)
    return {"truth": out_dir / "truth.npz", "ecu_stats": out_dir / "ecu_stats.json"}
