"""`acc-hil monitor` against real processes: the embedded bus, the ECU and the simulator, and the monitor in a
pseudo-terminal.

The monitor runs as its own process in a pty of a fixed size, as on an engineer's terminal: the test reads
what it draws (escape codes stripped, one screen per redraw) and types keys into it. Its counts are checked
against a python-can reader of our own on the same bus: both get every frame with the same bus timestamp, so
over the span the monitor reports they must agree exactly.
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import signal
import struct
import subprocess
import sys
import termios
import threading
import time
from collections import defaultdict

import can
import pytest

from calibration.monitor.tuning import offer, stepped
from calibration.monitor.view import sparkline
from conftest import LEAD_AHEAD_TOML, ROOT
from dbc import Network
from hilbase.errors import UserError
from hilbase.lifeline import Lifeline

MONITOR = [sys.executable, "-m", "calibration", "monitor"]
ECU_FRAMES = ("ACC_STATUS", "ACC_THROTTLE", "ACC_BRAKE")
NET = Network.load()
_ANSI = re.compile(r"\x1b\[[0-9;?]*[ -/]*[@-~]|\x1b[()][0-9A-Za-z]|\x1b[=>78]")


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """Bus, ECU and simulator (engaged behind a lead whose speed swings), until the ECU is following; the
    bus channel. Every child holds a lifeline: they end with this process whatever happens."""
    d = tmp_path_factory.mktemp("monitor")
    lifeline = Lifeline()
    procs = []

    def start(*args: str, **kw) -> subprocess.Popen:
        log = open(d / f"{args[1]}.log", "wb")
        procs.append(subprocess.Popen([sys.executable, *args], stderr=log, **kw, **lifeline.popen_kwargs()))
        return procs[-1]

    try:
        bus = start("-m", "embedded_bus", "--host", "127.0.0.1", "--port", "0", stdout=subprocess.PIPE, text=True)
        channel = bus.stdout.readline().strip()
        ecu = start("-m", "acc_ecu", "-i", "embedded", "-c", channel, stdout=subprocess.PIPE, text=True)
        assert ecu.stdout.readline().strip() == "ecu ready"
        scenario = d / "lead.toml"
        scenario.write_text(LEAD_AHEAD_TOML.format(duration=600.0, gap=40.0, lead=20.0, amplitude=3.0))
        with can.Bus(interface="embedded", channel=channel) as reader:
            _mode(reader, lambda mode: True)  # the ECU is on the bus: the driver's first press is not lost
            start("-m", "vehicle_sim", "-i", "embedded", "-c", channel, "--scenario", str(scenario),
                  stdout=subprocess.DEVNULL)
            _mode(reader, lambda mode: mode == "Follow")
        yield channel
    finally:
        for p in reversed(procs):
            p.send_signal(signal.SIGTERM)
            p.wait(10)
        lifeline.close()


def _mode(bus: can.BusABC, done, timeout_s: float = 60.0) -> None:
    """Read ACC_STATUS until its Mode, by DBC value name, satisfies ``done``."""
    status = NET.message("ACC_STATUS")
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = bus.recv(0.5)
        if m is not None and m.arbitration_id == status.frame_id and done(str(status.decode(m.data)["Mode"])):
            return
    raise AssertionError("the ECU did not get there")


class Reference:
    """Our own reader on the bus, in a thread: the bus timestamps of every frame, per id."""

    def __init__(self, channel: str):
        self.bus = can.Bus(interface="embedded", channel=channel)
        self.times: dict[int, list[float]] = defaultdict(list)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run)

    def _run(self) -> None:
        while not self._stop.is_set():
            m = self.bus.recv(0.1)
            if m is not None:
                self.times[m.arbitration_id].append(m.timestamp)

    def __enter__(self) -> Reference:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        time.sleep(0.2)  # frames on their way when the monitor stopped
        self._stop.set()
        self._thread.join()
        self.bus.shutdown()


class Terminal:
    """A process in a pseudo-terminal of its own (its controlling terminal, so a typed Ctrl-C reaches it)."""

    def __init__(self, args: list[str], cols: int = 180, rows: int = 60):
        master, slave = os.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", rows, cols, 0, 0))
        env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES", "NO_COLOR")}
        self.proc = subprocess.Popen(args, stdin=slave, stdout=slave, stderr=subprocess.PIPE, cwd=ROOT,
                                     env={**env, "TERM": "xterm-256color"}, start_new_session=True,
                                     preexec_fn=lambda: fcntl.ioctl(0, termios.TIOCSCTTY, 0))
        os.close(slave)
        self.master = master
        self.raw = bytearray()
        self.modes: list | None = None  # the terminal's settings once the process has ended
        self._reader = threading.Thread(target=self._read)
        self._reader.start()

    def _read(self) -> None:
        while True:
            try:
                data = os.read(self.master, 1 << 16)
            except OSError:  # EIO: the process closed its side
                return
            if not data:
                return
            self.raw += data

    def screens(self) -> list[str]:
        """Every complete screen drawn so far, plain text (rich starts each redraw at the home position)."""
        text = bytes(self.raw).decode(errors="replace").split("\x1b[H")
        return [_ANSI.sub("", s) for s in text[1:-1] if s.strip()]

    def wait_for(self, pattern: str, timeout_s: float = 30.0) -> re.Match:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            screens = self.screens()
            found = re.search(pattern, screens[-1]) if screens else None
            if found:
                return found
            assert self.proc.poll() is None, f"the monitor ended: {self.proc.stderr.read().decode()}"
            time.sleep(0.05)
        raise AssertionError(f"{pattern!r} not on the screen:\n{(self.screens() or [''])[-1]}")

    def type(self, keys: str) -> None:
        os.write(self.master, keys.encode())

    def finish(self, timeout_s: float = 60.0) -> tuple[int, str]:
        """Wait for the end; (exit status, stderr)."""
        _, err = self.proc.communicate(timeout=timeout_s)
        self._reader.join()
        self.modes = termios.tcgetattr(self.master)
        os.close(self.master)
        return self.proc.returncode, err.decode()


def _value(screen: str, label: str) -> str:
    return re.search(rf"{label}\s+(\S+)", screen).group(1)


def test_the_view_shows_the_ecu_by_value_names_and_counts_every_frame_it_sent(rig, tmp_path):
    out = tmp_path / "monitor.json"
    with Reference(rig) as ref:
        term = Terminal([*MONITOR, "-i", "embedded", "-c", rig, "--duration", "4", "--json-out", str(out)])
        status, err = term.finish()
    assert status == 0, err
    screens = [s for s in term.screens() if "ego speed" in s]
    assert len(screens) >= 2  # redrawn (4 Hz when the host allows: no rate is asserted)
    assert re.search(r"mode\s+Follow \(3\)", screens[-1]) and re.search(r"target\s+Target", screens[-1])
    assert re.search(r"FCW / AEB\s+Off / Normal", screens[-1]) and re.search(r"fault reason\s+None", screens[-1])
    speeds = {_value(s, "ego speed") for s in screens}
    gaps = {_value(s, r"target gap \(in lane\)") for s in screens}
    assert len(speeds) > 3 and len(gaps) > 3  # live values, not a still picture
    counts = [int(re.search(r"ACC_STATUS\s+(\d+)", s).group(1)) for s in screens]
    assert counts == sorted(counts) and counts[-1] > counts[0]
    assert any(c in screens[-1] for c in "▁▂▃▄▅▆▇█")  # trend lines

    record = json.loads(out.read_text())
    for name in ECU_FRAMES:
        m = record["messages"][name]
        assert m["last_t"] - m["first_t"] > 3.0  # it watched for most of its 4 s
        seen = [t for t in ref.times[m["id"]] if m["first_t"] <= t <= m["last_t"]]
        assert m["frames"] == len(seen), name  # not one frame the ECU sent in that span missed
    for name, m in record["messages"].items():
        assert m["crc_errors"] == m["counter_errors"] == m["range_errors"] == m["gaps"] == 0, (name, m["checks"])
    assert record["unknown"] == {} and record["error"] is None
    assert record["last"]["ACC_STATUS"]["Mode"] == 3
    assert f"{record['frames']} frames" in err and "0 E2E errors" in err


def test_ctrl_c_ends_it_cleanly_and_gives_the_terminal_back(rig):
    term = Terminal([*MONITOR, "-i", "embedded", "-c", rig])
    term.wait_for(r"ACC_STATUS\s+[1-9]")
    term.type("\x03")
    status, err = term.finish()
    assert status == 0 and "Traceback" not in err, err
    tail = bytes(term.raw[-200:])
    assert b"\x1b[?1049l" in tail and b"\x1b[?25h" in tail  # off the alternate screen, cursor shown again
    lflag = term.modes[3]
    assert lflag & termios.ECHO and lflag & termios.ICANON  # the keys' cbreak mode undone


def test_without_a_terminal_it_measures_for_a_script(rig, tmp_path):
    out = tmp_path / "m.json"
    r = subprocess.run([*MONITOR, "-i", "embedded", "-c", rig, "--duration", "1", "--json-out", str(out)],
                       stdin=subprocess.DEVNULL, capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert r.returncode == 0, r.stderr
    assert json.loads(out.read_text())["messages"]["ACC_STATUS"]["frames"] > 20
    assert "ACC_STATUS" in r.stdout  # the last view, printed once


def test_an_unreachable_bus_is_one_error_line_and_exit_2():
    r = subprocess.run([*MONITOR, "-i", "embedded", "-c", "127.0.0.1:1"], stdin=subprocess.DEVNULL,
                       capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert r.returncode == 2
    assert r.stderr.splitlines() == [r.stderr.strip()] and r.stderr.startswith("error: cannot open CAN bus")


def test_steps_are_one_percent_of_the_declared_range_and_names_are_checked():
    (p,) = offer(("switching.t_safety",), None)
    assert (p.lo, p.hi, p.step) == (1.0, 2.0, pytest.approx(0.01))
    assert stepped(1.12, p.step, 1) == 1.13 and stepped(1.12, p.step, -1) == 1.11
    with pytest.raises(UserError, match="did you mean switching.t_safety"):
        offer(("switching.t_safty",), None)
    with pytest.raises(UserError, match="only numbers"):
        offer(("controller",), None)


def test_a_trend_line_spans_the_window_scaled_to_its_range():
    samples = [(float(t), float(t)) for t in range(21)]  # a ramp over the 20 s window
    line, lo, hi = sparkline(samples, 20.0, width=8)
    assert line == "▁▂▃▄▅▆▇█" and (lo, hi) == (0.0, 20.0)
    assert sparkline([], 20.0, width=4)[0] == "    "


def test_xcp_keys_step_a_parameter_and_a_step_beyond_its_range_is_refused(rig, tmp_path):
    log, out = tmp_path / "changes.log", tmp_path / "m.json"
    term = Terminal([*MONITOR, "-i", "embedded", "-c", rig, "--xcp", "--param", "switching.t_safety",
                     "--step", "0.5", "--log", str(log), "--json-out", str(out)])
    term.wait_for(r"switching\.t_safety\s+1\.12\s")
    term.type("+")
    term.wait_for(r"switching\.t_safety\s+1\.62\s")
    term.type("+")
    term.wait_for(r"switching\.t_safety 1\.62 -> 2\.12: refused: ")
    term.wait_for(r"switching\.t_safety\s+1\.62\s")  # read back: the ECU kept its value
    term.type("q")
    status, err = term.finish()
    assert status == 0, err
    lines = log.read_text().splitlines()
    assert len(lines) == 2 and lines[0].endswith("switching.t_safety 1.12 -> 1.62"), lines
    assert "switching.t_safety 1.62 -> 2.12: refused: " in lines[1]
    xcp = json.loads(out.read_text())["xcp"]
    assert xcp["parameters"] == {"switching.t_safety": 1.62} and len(xcp["changes"]) == 2
