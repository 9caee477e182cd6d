"""A real-time run: bus server, ECU and simulator as separate OS processes, watched to the end.

This process logs every frame from its own bus connection (to disk at least
every 0.5 s, :mod:`calibration.tracefile`), waits for the ECU's first status
frame before starting the simulator (so the driver's t = 0 Set press is not
lost), then watches: a child that dies ends the run within ``WATCH_S`` with a
line naming it and how it ended, and the others are stopped. Ctrl-C and SIGTERM
stop the run the same way. Every child holds a lifeline
(:mod:`hilbase.lifeline`): if this process is killed outright, they stop by
themselves within a second, and the trace on disk is readable up to the last
flush.
"""

from __future__ import annotations

import select
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import can

from calibration.tracefile import TraceWriter
from dbc import Network
from dbc.bus import EMBEDDED, BusSpec, open_bus
from embedded_bus.client import node_stats
from hilbase.errors import UserError
from hilbase.lifeline import Lifeline, exited_by

_RESULTS = {"truth": "truth.npz", "ecu_stats": "ecu_stats.json", "sim_stats": "sim_stats.json",
            "bus_stats": "bus_stats.json"}
READY_TIMEOUT_S = 60.0   # the ECU designs its controllers before its first tick: seconds on a slow PC
WATCH_S = 0.1
STOP_TIMEOUT_S = 5.0


class Interrupted(Exception):
    """The user stopped the run (Ctrl-C or SIGTERM); ``signal_name`` says which."""

    def __init__(self, signal_name: str):
        super().__init__(signal_name)
        self.signal_name = signal_name


@dataclass(frozen=True, kw_only=True)
class RealtimeConfig:
    bus: BusSpec
    scenario: str
    out_dir: Path
    trace_path: Path
    tick_s: float
    duration_s: float
    params_path: str | None = None
    controller: str | None = None
    vehicle: str | None = None
    no_noise: bool = False
    dbc_path: str | None = None
    ecu_args: tuple[str, ...] = ()   # more options for the ECU (its XCP ids and secret file)


@dataclass
class Outcome:
    """How the run ended. ``reason`` is None when it ran to the scenario's end with every child alive."""

    reason: str | None = None
    reason_epoch_s: float | None = None  # when this process found it out
    interrupted: str | None = None   # "SIGINT" or "SIGTERM" when the user stopped it
    files: dict[str, Path] = field(default_factory=dict)  # what the children left: truth, *_stats
    node_stats: dict | None = None   # this process's view of the bus (embedded bus: latencies, gaps per id)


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
        time.sleep(WATCH_S)  # the notifier retries a dead bus at once: no busy loop until the run stops it


@dataclass
class _Child:
    name: str
    proc: subprocess.Popen
    log: Path

    def _lines(self) -> list[str]:
        return [l for l in self.log.read_text(errors="replace").splitlines() if l.strip()] if self.log.exists() else []

    def error_line(self) -> str:
        """The child's own last ``error:`` line, if it printed one, else where to look."""
        err = [l.removeprefix("error: ") for l in self._lines() if l.startswith("error:")]
        return f" ({err[-1]})" if err else f" (see {self.log.name})"

    def last_line(self) -> str:
        """What the child said last (its error, or the last line of a traceback), for when its log goes too."""
        lines = self._lines()
        err = [l.removeprefix("error: ") for l in lines if l.startswith("error:")]
        return err[-1] if err else (lines[-1].strip() if lines else exited_by(self.proc))


def _stop(proc: subprocess.Popen | None, sig=signal.SIGINT, timeout_s: float = STOP_TIMEOUT_S) -> None:
    if proc is None or proc.poll() is not None:
        return
    proc.send_signal(sig)
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _close(bus: can.BusABC) -> None:
    try:
        bus.shutdown()
    except OSError:
        can.BusABC.shutdown(bus)


class RealtimeRun:
    """:meth:`open` (may raise UserError: nothing started yet), then :meth:`run` (never raises for a failed
    child: the outcome says what happened)."""

    def __init__(self, cfg: RealtimeConfig, network: Network, on_ecu_ready=None):
        """``on_ecu_ready(spec)``: called once the ECU sends (a tool may attach to the bus from then on)."""
        self.cfg, self.network, self.on_ecu_ready = cfg, network, on_ecu_ready
        self.lifeline = Lifeline()
        self.children: list[_Child] = []
        self.bus_child: _Child | None = None
        self.spec = cfg.bus
        self.bus: can.BusABC | None = None

    def _python(self, name: str, module: str, args: list[str], log: Path, **kw) -> _Child:
        with log.open("wb") as err:
            proc = subprocess.Popen([sys.executable, "-m", module, *args], stderr=err,
                                    stdout=kw.pop("stdout", subprocess.DEVNULL), **self.lifeline.popen_kwargs(), **kw)
        return _Child(name, proc, log)

    def open(self) -> None:
        """Start the embedded bus if asked for, and connect this process to the bus; on any failure nothing
        is left running."""
        out = self.cfg.out_dir
        for name in (*_RESULTS.values(), self.cfg.trace_path.name):  # a reused folder: no file of an older run
            (out / name).unlink(missing_ok=True)
        try:
            if self.spec.needs_server:
                args = ["--host", "127.0.0.1", "--port", "0", "--stats-out", str(out / "bus_stats.json")]
                if self.spec.bitrate is not None:
                    args += ["-b", str(self.spec.bitrate)]
                self.bus_child = self._python("embedded bus", "embedded_bus", args, out / "bus.log",
                                              stdout=subprocess.PIPE)
                line = self._first_line(self.bus_child, 30.0)
                if not line:
                    raise UserError(f"the embedded bus did not start: {self.bus_child.last_line()}")
                self.spec = BusSpec(EMBEDDED, line, self.spec.bitrate)
            self.bus = open_bus(self.spec)
        except OSError as e:
            self.close()
            raise UserError(f"cannot start the run in {out}: {e.strerror or e}") from None
        except BaseException:
            self.close()
            raise

    @staticmethod
    def _first_line(child: _Child, timeout_s: float) -> str:
        ready, _, _ = select.select([child.proc.stdout], [], [], timeout_s)
        return child.proc.stdout.readline().decode().strip() if ready else ""

    def run(self) -> Outcome:
        cfg, out = self.cfg, Outcome()
        trace = TraceWriter(cfg.trace_path)
        watch = _Watch(self.network.frame_id("ACC_STATUS"))
        notifier = can.Notifier(self.bus, [trace, watch], timeout=0.1)
        previous_term = signal.signal(signal.SIGTERM, _raise_interrupted)
        try:
            out.reason = self._start_and_watch(watch)
        except (KeyboardInterrupt, Interrupted) as e:
            out.interrupted = e.signal_name if isinstance(e, Interrupted) else "SIGINT"
            out.reason = f"interrupted ({'Ctrl-C' if out.interrupted == 'SIGINT' else out.interrupted})"
        finally:
            out.reason_epoch_s = time.time() if out.reason is not None else None
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not cut the clean-up short
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            try:
                for child in reversed(self.children):  # simulator first: it writes the truth on the way out
                    _stop(child.proc)
                notifier.stop()   # also stops its listeners: the trace is complete and closed
                out.node_stats = node_stats(self.bus) if self.bus is not None else None
                self.close()
            finally:
                signal.signal(signal.SIGINT, signal.default_int_handler)
                signal.signal(signal.SIGTERM, previous_term)
        out.files = {k: cfg.out_dir / v for k, v in _RESULTS.items() if (cfg.out_dir / v).exists()}
        return out

    def _start_and_watch(self, watch: _Watch) -> str | None:
        """Start ECU and simulator, watch until the simulator is done; the reason the run failed, or None."""
        cfg, out = self.cfg, self.cfg.out_dir
        common = [*self.spec.args(), *(["--dbc", cfg.dbc_path] if cfg.dbc_path else [])]
        ecu_args = [*common, "--tick-ms", f"{cfg.tick_s * 1e3:g}", "--stats-out", str(out / "ecu_stats.json")]
        ecu_args += ["--params", cfg.params_path] if cfg.params_path else []
        ecu_args += ["--controller", cfg.controller] if cfg.controller else []
        ecu_args += list(cfg.ecu_args)
        ecu = self._python("ECU", "acc_ecu", ecu_args, out / "ecu.log")
        self.children.append(ecu)
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not watch.seen.wait(WATCH_S):
            if (dead := self._dead()) is not None:
                return dead
            if time.monotonic() > deadline:
                return f"the ECU sent no ACC_STATUS frame within {READY_TIMEOUT_S:.0f} s on {self.spec.describe()}"
        if self.on_ecu_ready is not None:
            self.on_ecu_ready(self.spec)
        sim_args = [*common, "--scenario", cfg.scenario, "--truth-out", str(out / "truth.npz"),
                    "--stats-out", str(out / "sim_stats.json")]
        sim_args += ["--vehicle", cfg.vehicle] if cfg.vehicle else []
        sim_args += ["--no-noise"] if cfg.no_noise else []
        sim = self._python("simulator", "vehicle_sim", sim_args, out / "sim.log")
        self.children.append(sim)
        t0 = time.monotonic()
        limit = cfg.duration_s + 60.0
        while True:
            if sim.proc.poll() is not None:
                if sim.proc.returncode != 0:
                    return (f"the simulator ended with {exited_by(sim.proc)} at t = {time.monotonic() - t0:.1f} s"
                            f"{sim.error_line()}")
                return self._dead()
            if (dead := self._dead()) is not None:
                return f"{dead} at t = {time.monotonic() - t0:.1f} s"
            if watch.error is not None:
                return f"lost the bus ({self.spec.describe()}) at t = {time.monotonic() - t0:.1f} s: {watch.error}"
            if time.monotonic() - t0 > limit:
                return f"the simulator did not finish within {limit:.0f} s"
            time.sleep(WATCH_S)

    def _dead(self) -> str | None:
        """Which child (other than a simulator that finished) has ended, as an error line."""
        for child in [*([self.bus_child] if self.bus_child else []), *self.children]:
            if child.name != "simulator" and child.proc.poll() is not None:
                return f"the {child.name} ended with {exited_by(child.proc)}{child.error_line()}"
        return None

    def close(self) -> None:
        """Close this process's bus connection and stop the embedded bus (it writes its statistics)."""
        if self.bus is not None:
            _close(self.bus)
            self.bus = None
        if self.bus_child is not None:
            _stop(self.bus_child.proc, signal.SIGTERM)
        self.lifeline.close()


def _raise_interrupted(signum, _frame):
    raise Interrupted(signal.Signals(signum).name)
