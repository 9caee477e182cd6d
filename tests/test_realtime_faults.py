"""Real time when things go wrong, with real processes: dead children, signals to the parent, host stalls,
a replayed and a spoofed frame beside the live senders, a flood.

Every assertion is about behaviour (what was detected, what was kept, who is left
running), never about how fast the host was: a stall here is made on purpose
with SIGSTOP, the way a shared VM stalls every process at once.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pytest

from conftest import flood
from dbc import Network
from vehicle_sim.truth import load as load_truth

NET = Network.load()
SCENARIO = """
name = "rt-follow"
duration_s = {duration}
[ego]
initial_speed_mps = 15.0
set_speed_mps = 20.0
time_gap_s = 1.5
engaged = true
[[targets]]
initial_gap_m = 27.5
lane = 0
speed_t_s = [0.0]
speed_mps = [15.0]
[sensors]
noise = false
"""


def _scenario(tmp_path: Path, duration: float) -> Path:
    p = tmp_path / "rt.toml"
    p.write_text(SCENARIO.format(duration=duration))
    return p


def _start(tmp_path: Path, duration: float, *extra: str) -> tuple[subprocess.Popen, Path]:
    """`acc-hil run` in its own session, SIGINT at its default (as from a terminal)."""
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "calibration", "run", "--scenario", str(_scenario(tmp_path, duration)),
                             "--out", str(out), "--json", *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    return proc, out


def _children(ppid: int) -> dict[int, str]:
    """pid -> command line of every live child of ``ppid`` (the run's children have sessions of their own)."""
    out = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
                state, parent = stat.rsplit(")", 1)[1].split()[:2]
                if int(parent) == ppid and state != "Z":
                    out[int(entry)] = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode()
            except (OSError, ValueError, IndexError):
                pass
    return out


def _child(proc: subprocess.Popen, module: str, timeout_s: float = 60.0) -> int:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for pid, cmd in _children(proc.pid).items():
            if f"-m {module} " in cmd + " ":
                return pid
        time.sleep(0.1)
    raise AssertionError(f"no {module} child")


def _running(proc: subprocess.Popen, out: Path, timeout_s: float = 60.0) -> list[int]:
    """Wait until the simulator sends (its frames are in the run's trace: the run is under way, however long
    its start took) and one more second; the run's children."""
    _child(proc, "vehicle_sim", timeout_s)
    deadline = time.monotonic() + timeout_s
    vehicle_state = Network.load().frame_id("VEHICLE_STATE")
    while not any(f.arbitration_id == vehicle_state for f in _frames(out / "trace.blf")):
        assert time.monotonic() < deadline, "the simulator never sent"
        time.sleep(0.2)
    time.sleep(1.0)
    return list(_children(proc.pid))


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _gone(pids: list[int], within_s: float) -> bool:
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        if not any(_alive(p) for p in pids):
            return True
        time.sleep(0.05)
    return False


def _frames(path: Path) -> list[can.Message]:
    frames = []
    try:
        with can.LogReader(str(path)) as reader:
            frames.extend(reader)
    except Exception:  # a trace cut short by a kill: what came before its end
        pass
    return frames


@pytest.mark.parametrize("victim, name", [("vehicle_sim", "simulator"), ("acc_ecu", "ECU")])
def test_a_child_killed_mid_run_ends_the_run_within_a_second_and_keeps_what_was_done(tmp_path, victim, name):
    proc, out = _start(tmp_path, 30.0)
    children = _running(proc, out)
    os.kill(_child(proc, victim), signal.SIGKILL)
    killed = time.time()
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    lines = [l for l in err.splitlines() if l.startswith("error:")]
    assert len(lines) == 1 and f"the {name} ended with signal SIGKILL" in lines[0] and "partial results" in lines[0]
    assert "Traceback" not in err
    assert _gone(children, 2.0)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and name in summary["incomplete_reason"]
    assert summary["supervision"]["failed_at_epoch_s"] - killed < 1.0  # noticed within a second
    assert len(_frames(out / "trace.blf")) == summary["frames_logged"] > 0  # how many depends on the host's speed


def test_sigterm_to_the_parent_stops_the_run_as_ctrl_c_does(tmp_path):
    proc, out = _start(tmp_path, 30.0)
    children = _running(proc, out)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "interrupted at t = " in err and "Traceback" not in err
    assert _gone(children, 2.0)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and "SIGTERM" in summary["incomplete_reason"]
    assert 0.5 < summary["duration_s"] < 30.0  # the simulator wrote its truth up to where it was
    assert (out / "truth.npz").exists() and (out / "report.png").exists()


def test_ctrl_c_stops_every_child_and_keeps_trace_and_summary(tmp_path):
    """SIGINT to the foreground process group, as a terminal's Ctrl-C sends it."""
    proc, out = _start(tmp_path, 30.0)
    children = _running(proc, out)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert _gone(children, 2.0) and "Traceback" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and len(_frames(out / "trace.blf")) > 500
    assert summary["duration_s"] > 0.5 and (out / "truth.npz").exists()  # the simulator stopped cleanly
    for log in ("ecu.log", "sim.log", "bus.log"):
        assert "Traceback" not in (out / log).read_text(), log


def test_sigkill_of_the_parent_leaves_no_child_and_a_readable_trace(tmp_path):
    proc, out = _start(tmp_path, 30.0)
    children = _running(proc, out)
    time.sleep(2.0)
    assert len(children) == 3  # bus, ECU, simulator
    proc.kill()
    killed_at = time.time()
    proc.communicate(timeout=10)
    assert _gone(children, 2.0), [c for c in children if _alive(c)]
    frames = _frames(out / "trace.blf")
    assert frames and frames[-1].timestamp > killed_at - 1.0  # readable up to within a second of the kill


def _rt_frames(out: Path) -> tuple[list[can.Message], dict]:
    return _frames(out / "trace.blf"), json.loads((out / "summary.json").read_text())


def test_a_whole_machine_stall_is_not_an_input_fault_but_a_stalled_sender_is(tmp_path):
    """SIGSTOP of every process of the run for 100 ms, three times, stalls it as the VM does: no fault.
    Then the simulator alone, for 300 ms: its frames are genuinely missing, and the ECU faults."""
    proc, out = _start(tmp_path, 12.0)
    everyone = [proc.pid, *_running(proc, out)]
    for _ in range(3):
        for pid in everyone:
            os.kill(pid, signal.SIGSTOP)
        time.sleep(0.1)
        for pid in everyone:
            os.kill(pid, signal.SIGCONT)
        time.sleep(1.0)
    stall_end = time.time()
    sim = _child(proc, "vehicle_sim")
    os.kill(sim, signal.SIGSTOP)
    time.sleep(0.3)
    os.kill(sim, signal.SIGCONT)
    _, err = proc.communicate(timeout=60)
    frames, summary = _rt_frames(out)
    assert summary["tick"]["overruns"] >= 3  # the ECU was held up each time: the stalls happened
    t0 = load_truth(out / "truth.npz")[1]["t0_epoch"]
    faults = summary["faults"]
    before = [f for f in faults if f["t_s"] + t0 < stall_end]
    assert before == [], (before, err)
    # every input the simulator sends goes stale; which monitor reports first depends on where in its cycle
    # each frame was when the simulator stopped (a camera frame 40 ms old times out before a fresh
    # VEHICLE_STATE does)
    assert faults and faults[0]["reason"] == "INPUT_STALE"
    assert faults[0]["source"] in ("VEHICLE_STATE", "WHEEL_SPEEDS", "DRIVER", "RADAR", "CAMERA"), faults[0]
    assert proc.returncode == 1 and "ECU fault" in err


def _channel(proc: subprocess.Popen) -> str:
    cmd = _children(proc.pid)[_child(proc, "acc_ecu")].split()
    return cmd[cmd.index("-c") + 1]


def test_a_replayed_frame_and_a_spoofed_brake_beside_the_live_senders_are_detected_and_not_applied(tmp_path):
    proc, out = _start(tmp_path, 12.0)
    _running(proc, out)
    with can.Bus(interface="embedded", channel=_channel(proc)) as bus:
        captured = None
        while captured is None:  # one VEHICLE_STATE frame off the bus, to replay
            m = bus.recv(1.0)
            if m is not None and m.arbitration_id == NET.frame_id("VEHICLE_STATE"):
                captured = m
        t_replay = time.time()
        while time.time() - t_replay < 1.5:
            bus.send(can.Message(arbitration_id=captured.arbitration_id, data=captured.data, is_extended_id=False))
            time.sleep(0.01)
        time.sleep(2.0)
        spoofer = NET.transmitter()  # the data IDs are in the public DBC: a valid E2E
        t_spoof = time.time()
        while time.time() - t_spoof < 1.5:
            bus.send(spoofer.encode("ACC_BRAKE", {"BrakeActive": 1, "BrakePressure": 150.0, "EmergencyBrake": 1}))
            time.sleep(0.01)
    _, err = proc.communicate(timeout=60)
    frames, summary = _rt_frames(out)
    truth, meta = load_truth(out / "truth.npz")
    t0 = meta["t0_epoch"]
    replay = [f for f in summary["faults"] if f["source"] == "VEHICLE_STATE"]
    assert replay and replay[0]["reason"] in ("E2E_SEQUENCE", "E2E_REPEATED")
    assert replay[0]["t_s"] + t0 - t_replay < 0.2  # within a few cycles
    # The spoofer's counter runs on its own: when it happens to follow the last accepted one (about one
    # spoof in 16) its frame passes the sequence check, and the real sender's then look out of sequence,
    # until the window's error limit invalidates the channel. So 150 bar may act for a few cycles, never
    # longer than the loss timeout.
    dt = float(truth["t_s"][1] - truth["t_s"][0])
    assert np.count_nonzero(truth["brake_cmd_bar"] >= 100.0) * dt <= 0.1
    sim = json.loads((out / "sim_stats.json").read_text())["supervision"]
    assert any(e["fallback"] and "ACC_BRAKE" in e["reason"] for e in sim["actuators"]["fallbacks"])
    assert sim["id_conflicts"] > 100  # the replayed VEHICLE_STATE, seen by its real sender
    ecu = json.loads((out / "ecu_stats.json").read_text())["supervision"]
    assert ecu["id_conflicts"] > 100  # the spoofed ACC_BRAKE, seen by its real sender
    assert summary["collision"] is False


def test_a_flood_starves_lower_ids_while_it_lasts_and_leaves_no_backlog(tmp_path):
    proc, out = _start(tmp_path, 10.0)
    _running(proc, out)
    with can.Bus(interface="embedded", channel=_channel(proc)) as bus:
        t_start, t_end, n = flood(bus, 1.0)
    proc.communicate(timeout=60)
    frames, summary = _rt_frames(out)
    flooded = np.array([f.timestamp for f in frames if f.arbitration_id == 0x001])
    vs = np.array([f.timestamp for f in frames if f.arbitration_id == NET.frame_id("VEHICLE_STATE")])
    during = vs[(vs > t_start + 0.1) & (vs < t_end - 0.05)]
    assert len(flooded) < n and summary["bus"]["dropped"]  # what the bitrate could not carry was dropped
    assert len(during) < 0.2 * 100 * (t_end - t_start)   # starved by priority (normally 100 a second)
    assert not np.any(flooded > t_end + 0.1)                # no backlog outlives the flood
    after = vs[vs > t_end]
    assert after.size and after[0] - t_end < 0.1          # VEHICLE_STATE back within 100 ms
    assert np.max(np.diff(after[after < t_end + 2.0])) < 0.03  # and on its cycle again
