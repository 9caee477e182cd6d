"""Real processes over the real embedded bus: a whole closed-loop run, compared with SIL.

The run is compared with SIL on the same scenario (noise off): the two must agree
within a small tolerance, since they run the same node code and differ only in
clocks and bus latency.
"""

from __future__ import annotations

import json

import can
import cantools
import numpy as np
import pytest

from conftest import FOLLOW_TOML, acc_hil, sil_summary
from dbc import DEFAULT_DBC
from vehicle_sim import scenario as scenarios


# Following, the lead slows down, then leaves the lane: FOLLOW -> CRUISE within 9 s.
RT_TOML = FOLLOW_TOML.format(duration=9.0, gap=24.0, lead_end=12.0, noise="false").replace(
    "speed_mps = [15.0, 15.0, 12.0]",
    "speed_mps = [15.0, 15.0, 12.0]\nlane_change_at_s = 6.0\nlane_change_to = 1\nlane_change_duration_s = 1.5")


@pytest.fixture(scope="module")
def realtime_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("rt")
    sc = d / "short.toml"
    sc.write_text(RT_TOML)
    r = acc_hil("run", "--scenario", str(sc), "--out", str(d / "out"), "--json", timeout=90)
    assert r.returncode == 0, r.stderr
    return sc, d / "out", json.loads(r.stdout)


def test_realtime_run_writes_a_readable_decodable_trace(realtime_run):
    _, out, summary = realtime_run
    assert {p.name for p in out.iterdir()} >= {"trace.blf", "summary.json", "report.png"}
    assert json.loads((out / "summary.json").read_text()) == summary
    db = cantools.database.load_file(DEFAULT_DBC, strict=True)
    with can.LogReader(str(out / "trace.blf")) as reader:
        frames = list(reader)
    assert len(frames) == summary["frames_logged"] > 4000
    names = {db.get_message_by_frame_id(f.arbitration_id).name for f in frames}
    assert names == {m.name for m in db.messages}
    for f in frames:
        db.decode_message(f.arbitration_id, f.data)  # every frame decodes
    assert summary["mode"] == "real-time" and summary["tick"]["clock"] == "wall"
    assert summary["tick"]["period_mean_ms"] == pytest.approx(10.0, abs=0.5)
    assert summary["tick"]["ticks"] > 700


def _mode_timeline(blf) -> list[tuple[float, str, str]]:
    """(t, mode, fault reason) at every change of ACC_STATUS, for failure messages: what the ECU did."""
    from acc_ecu.signals import FaultReason, Mode
    db = cantools.database.load_file(DEFAULT_DBC)
    status = db.get_message_by_name("ACC_STATUS")
    out, prev, t0 = [], None, None
    with can.LogReader(str(blf)) as reader:
        for f in reader:
            t0 = f.timestamp if t0 is None else t0
            if f.arbitration_id == status.frame_id:
                d = db.decode_message(f.arbitration_id, f.data, decode_choices=False)
                now = (Mode(d["Mode"]).name, FaultReason(d["FaultReason"]).name)
                if now != prev:
                    out.append((round(f.timestamp - t0, 3), *now))
                    prev = now
    return out


def test_realtime_agrees_with_sil(network, realtime_run):
    sc_path, out, rt = realtime_run
    # A fault cancels ACC, and the rest of the run cannot agree; it means the host starved a process
    # for more than 3 cycles (30 ms for VEHICLE_STATE), which the jitter figures then show.
    blf = out / "trace.blf"  # messages are evaluated only on failure: the timeline decodes the whole trace
    assert rt["fault_count"] == 0, f"real-time run faulted: host too loaded? {_mode_timeline(blf)}, tick {rt['tick']}"
    sil, data = sil_summary(network, scenarios.load(sc_path))
    from vehicle_sim.truth import load
    truth, _ = load(out / "truth.npz")
    t = data.truth["t_s"]
    v_rt = np.interp(t, truth["t_s"], truth["ego_speed_mps"])
    g_rt = np.interp(t, truth["t_s"], np.where(np.isfinite(truth["gap_m"]), truth["gap_m"], np.nan))
    assert np.max(np.abs(v_rt - data.truth["ego_speed_mps"])) < 0.15, _mode_timeline(blf)
    in_lane = np.isfinite(data.truth["gap_m"])
    assert np.array_equal(np.isfinite(g_rt[1:-1]), in_lane[1:-1])  # the lead leaves at the same time
    assert np.max(np.abs(g_rt - data.truth["gap_m"])[in_lane]) < 0.4
    for key, tol in [("min_gap_m", 0.3), ("rms_distance_error_m", 0.3), ("final_speed_mps", 0.1),
                     ("min_accel_mps2", 0.25), ("max_accel_mps2", 0.25)]:
        assert rt[key] == pytest.approx(sil[key], abs=tol), key
    assert rt["collision"] == sil["collision"] is False
    assert rt["actuator_overlap_ticks"] == 0 and rt["mode_switches"] == sil["mode_switches"] == 1


@pytest.mark.parametrize("fmt", ["asc", "log"])
def test_other_trace_formats_read_back(tmp_path, fmt):
    r = acc_hil("run", "--sil", "--scenario", "cruise-30kph", "--trace-format", fmt, "--out", str(tmp_path / "o"),
                "--json")
    assert r.returncode == 0, r.stderr
    with can.LogReader(str(tmp_path / "o" / f"trace.{fmt}")) as reader:
        n = sum(1 for _ in reader)
    assert n == json.loads(r.stdout)["frames_logged"] > 10000


def _af_can_available() -> str | None:
    import socket
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no AF_CAN"
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError as e:
        return f"the kernel has no SocketCAN (AF_CAN: {e.strerror})"
    if not __import__("os").path.exists("/sys/class/net/vcan0"):
        return "no vcan0: sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0"
    return None


def test_socketcan_vcan0_closed_loop(tmp_path):
    reason = _af_can_available()
    if reason:
        pytest.skip(reason)
    sc = tmp_path / "s.toml"
    sc.write_text(FOLLOW_TOML.format(duration=4.0, gap=24.0, lead_end=15.0, noise="false"))
    r = acc_hil("run", "-i", "socketcan", "-c", "vcan0", "--scenario", str(sc), "--out", str(tmp_path / "o"), "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["frames_logged"] > 2000


REQUIRED_SUMMARY_KEYS = {"scenario", "controller", "duration_s", "collision", "min_gap_m", "min_ttc_s",
                         "rms_distance_error_m", "rms_rel_speed_mps", "max_accel_mps2", "min_accel_mps2",
                         "jerk_p95_mps3", "mode_switches", "actuator_overlap_ticks", "final_speed_mps",
                         "frames_logged", "tick"}


def test_summary_has_every_required_key(realtime_run):
    _, _, summary = realtime_run
    assert REQUIRED_SUMMARY_KEYS <= set(summary)
    assert {"period_mean_ms", "jitter_p99_ms", "overruns"} <= set(summary["tick"])
