"""The ECU as an XCP slave, and `acc-hil xcp` as its master (pyxcp), on the real embedded bus.

Pure slave tests drive :class:`acc_ecu.xcp.slave.XcpSlave` with command frames;
the rest start real processes: the bus server and the ECU (with the simulator
for the closed-loop test) and attach pyxcp over the bus.
"""

from __future__ import annotations

import json
import re
import struct
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from a2l.access import CMD_ID, DEV_SECRET, RES_ID, key_for
from a2l.layout import LAYOUT, MEAS_BASE
from acc_ecu.params import EcuParams, load_params
from acc_ecu.xcp.memory import Memory
from acc_ecu.xcp.protocol import Cmd, Err
from acc_ecu.xcp.slave import XcpSlave
from calibration.xcp.session import XcpSession
from dbc import Network
from dbc.bus import BusSpec
from hilbase.errors import UserError
from tests.conftest import acc_hil

T_SAFETY = LAYOUT.characteristic("switching.t_safety")
ERR_CODES = {e.value for e in Err}


# --- the slave alone --------------------------------------------------------------------------------------------

def _slave(params: EcuParams | None = None) -> XcpSlave:
    return XcpSlave(Memory(LAYOUT, params or EcuParams()), DEV_SECRET, 0.01, clock_us=lambda: 0,
                    random_bytes=lambda n: bytes(range(1, n + 1)))


def _cmd(slave: XcpSlave, *data: int) -> bytes:
    answers = slave.handle(bytes(data))
    assert len(answers) == 1, answers
    return answers[0]


def _unlock(slave: XcpSlave, resource: int) -> None:
    seed = _cmd(slave, Cmd.GET_SEED, 0, resource)[2:]
    _cmd(slave, Cmd.UNLOCK, 6, *key_for(DEV_SECRET, resource, seed))


def _write(slave: XcpSlave, address: int, data: bytes) -> bytes:
    _cmd(slave, Cmd.SET_MTA, 0, 0, 0, *struct.pack("<I", address))
    return _cmd(slave, Cmd.DOWNLOAD, len(data), *data)


def test_the_slave_is_silent_until_connect_and_refuses_writes_until_unlocked():
    s = _slave()
    assert s.handle(bytes([Cmd.GET_STATUS])) == []
    assert _cmd(s, Cmd.CONNECT, 0)[:2] == bytes([0xFF, 0x05])   # CAL/PAG and DAQ offered
    assert _cmd(s, Cmd.GET_STATUS)[2] == 0x05                    # ... and locked
    assert _write(s, T_SAFETY.address, T_SAFETY.encode(1.5)) == bytes([0xFE, Err.ACCESS_LOCKED])
    assert _cmd(s, Cmd.FREE_DAQ) == bytes([0xFE, Err.ACCESS_LOCKED])
    _unlock(s, 0x01)
    assert _write(s, T_SAFETY.address, T_SAFETY.encode(1.5)) == b"\xff"
    assert s.memory.ecu_params().switching.t_safety == 1.5
    assert _cmd(s, Cmd.GET_STATUS)[2] == 0x04                    # DAQ still locked


def test_a_wrong_key_is_refused_and_ends_the_session():
    s = _slave()
    _cmd(s, Cmd.CONNECT, 0)
    _cmd(s, Cmd.GET_SEED, 0, 0x01)
    assert _cmd(s, Cmd.UNLOCK, 6, 1, 2, 3, 4, 5, 6) == bytes([0xFE, Err.ACCESS_LOCKED])
    assert s.handle(bytes([Cmd.GET_STATUS])) == []   # disconnected


def test_an_out_of_range_or_inconsistent_write_leaves_the_page_unchanged():
    s = _slave()
    _cmd(s, Cmd.CONNECT, 0)
    _unlock(s, 0x01)
    before = bytes(s.memory.pages[0])
    assert _write(s, T_SAFETY.address, T_SAFETY.encode(2.5)) == bytes([0xFE, Err.OUT_OF_RANGE])
    aeb = LAYOUT.characteristic("safety.aeb_ttc_s")   # in range, but not below fcw_ttc_s (2.5)
    assert _write(s, aeb.address, aeb.encode(3.0)) == bytes([0xFE, Err.OUT_OF_RANGE])
    ctrl = LAYOUT.characteristic("controller")
    assert _write(s, ctrl.address, bytes([99])) == bytes([0xFE, Err.OUT_OF_RANGE])
    assert bytes(s.memory.pages[0]) == before and s.memory.version == 0


def test_pages_reference_is_read_only_and_copy_restores_it():
    s = _slave()
    _cmd(s, Cmd.CONNECT, 0)
    _unlock(s, 0x01)
    _write(s, T_SAFETY.address, T_SAFETY.encode(1.5))
    assert _cmd(s, Cmd.SET_CAL_PAGE, 0x01, 0, 1) == b"\xff"          # the ECU runs on the reference page
    assert s.memory.ecu_params().switching.t_safety == 1.12
    assert _cmd(s, Cmd.GET_CAL_PAGE, 0x01, 0)[3] == 1
    assert _cmd(s, Cmd.SET_CAL_PAGE, 0x02, 0, 1) == b"\xff"          # XCP too: it cannot be written
    assert _write(s, T_SAFETY.address, T_SAFETY.encode(1.3)) == bytes([0xFE, Err.WRITE_PROTECTED])
    assert _cmd(s, Cmd.COPY_CAL_PAGE, 0, 0, 0, 1) == bytes([0xFE, Err.WRITE_PROTECTED])
    _cmd(s, Cmd.SET_CAL_PAGE, 0x83, 0, 0)
    assert s.memory.ecu_params().switching.t_safety == 1.5
    assert _cmd(s, Cmd.COPY_CAL_PAGE, 0, 1, 0, 0) == b"\xff"
    assert s.memory.ecu_params().switching.t_safety == 1.12


def test_master_block_download_applies_once_complete():
    s = _slave()
    _cmd(s, Cmd.CONNECT, 0)
    _unlock(s, 0x01)
    d0 = LAYOUT.characteristic("spacing.d0_m")
    data = b"".join(LAYOUT.characteristic(n).encode(v) for n, v in
                    (("spacing.d0_m", 7.0), ("spacing.default_time_gap_s", 2.0), ("spacing.time_gap_min_s", 1.0)))
    _cmd(s, Cmd.SET_MTA, 0, 0, 0, *struct.pack("<I", d0.address))
    assert s.handle(bytes([Cmd.DOWNLOAD, 12, *data[:6]])) == []
    assert s.handle(bytes([Cmd.DOWNLOAD_NEXT, 6, *data[6:]])) == [b"\xff"]
    sp = s.memory.ecu_params().spacing
    assert (sp.d0_m, sp.default_time_gap_s, sp.time_gap_min_s) == (7.0, 2.0, 1.0)
    assert _cmd(s, Cmd.DOWNLOAD_NEXT, 6, 0, 0, 0, 0, 0, 0) == bytes([0xFE, Err.SEQUENCE])


def _daq_ready(s: XcpSlave) -> None:
    _cmd(s, Cmd.CONNECT, 0)
    _unlock(s, 0x04)
    for frame in ((Cmd.FREE_DAQ,), (Cmd.ALLOC_DAQ, 0, 1, 0), (Cmd.ALLOC_ODT, 0, 0, 0, 1)):
        assert _cmd(s, *frame) == b"\xff"


def test_a_daq_pointer_into_a_reallocated_odt_is_gone():
    s = _slave()
    _daq_ready(s)
    _cmd(s, Cmd.ALLOC_ODT_ENTRY, 0, 0, 0, 0, 3)
    _cmd(s, Cmd.SET_DAQ_PTR, 0, 0, 0, 0, 2)
    _cmd(s, Cmd.ALLOC_ODT_ENTRY, 0, 0, 0, 0, 1)   # the ODT now has one entry: entry 2 is no more
    assert _cmd(s, Cmd.WRITE_DAQ, 0xFF, 4, 0, *struct.pack("<I", MEAS_BASE)) == bytes([0xFE, Err.SEQUENCE])


def test_a_daq_list_whose_dtos_would_not_fit_a_frame_does_not_start():
    s = _slave()
    _daq_ready(s)
    _cmd(s, Cmd.ALLOC_ODT_ENTRY, 0, 0, 0, 0, 2)
    assert _cmd(s, Cmd.SET_DAQ_LIST_MODE, 0x10, 0, 0, 0, 0, 1, 0) == b"\xff"   # timestamps: 3 bytes left
    _cmd(s, Cmd.SET_DAQ_PTR, 0, 0, 0, 0, 0)
    assert _cmd(s, Cmd.WRITE_DAQ, 0xFF, 4, 0, *struct.pack("<I", MEAS_BASE)) == bytes([0xFE, Err.DAQ_CONFIG])
    assert _cmd(s, Cmd.WRITE_DAQ, 0xFF, 3, 0, *struct.pack("<I", MEAS_BASE)) == b"\xff"
    _cmd(s, Cmd.SET_DAQ_LIST_MODE, 0x00, 0, 0, 0, 0, 1, 0)
    _cmd(s, Cmd.SET_DAQ_PTR, 0, 0, 0, 0, 1)
    assert _cmd(s, Cmd.WRITE_DAQ, 0xFF, 4, 0, *struct.pack("<I", MEAS_BASE + 4)) == b"\xff"  # 7 bytes: fits
    _cmd(s, Cmd.SET_DAQ_LIST_MODE, 0x10, 0, 0, 0, 0, 1, 0)   # ... until the timestamp takes 4 of them
    assert _cmd(s, Cmd.START_STOP_DAQ_LIST, 1, 0, 0) == bytes([0xFE, Err.DAQ_CONFIG])
    assert s.event() == []
    _cmd(s, Cmd.SET_DAQ_LIST_MODE, 0x00, 0, 0, 0, 0, 1, 0)
    assert _cmd(s, Cmd.START_STOP_DAQ_LIST, 1, 0, 0) == b"\xff\x00"
    assert [len(d) for d in s.event()] == [8]


def test_every_a2l_address_holds_its_value_in_the_slave():
    params = load_params(None)
    s = _slave(params)
    _cmd(s, Cmd.CONNECT, 0)
    for c in LAYOUT.characteristics:
        got = _cmd(s, Cmd.SHORT_UPLOAD, c.size, 0, 0, *struct.pack("<I", c.address))[1:]
        assert got == c.encode(_field(params, c.key)), c.name
    for m in LAYOUT.measurements:
        assert _cmd(s, Cmd.SHORT_UPLOAD, m.size, 0, 0, *struct.pack("<I", m.address))[0] == 0xFF, m.name
    epk = b"".join(_cmd(s, Cmd.SHORT_UPLOAD, 4, 0, 0, *struct.pack("<I", 0x1000 + i))[1:] for i in range(0, 32, 4))
    assert epk.rstrip(b"\0").decode() == LAYOUT.epk


def _field(obj, key):
    for k in key:
        obj = getattr(obj, k)
    return obj


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.one_of(st.binary(min_size=0, max_size=8),
                          st.builds(lambda c, rest: bytes([c]) + rest, st.sampled_from([int(c) for c in Cmd]),
                                    st.binary(max_size=7))),
                min_size=1, max_size=40))
def test_fuzzed_frames_never_crash_and_get_valid_answers(frames):
    s = _slave()
    _cmd(s, Cmd.CONNECT, 0)
    _unlock(s, 0x01)
    _unlock(s, 0x04)
    for f in frames:
        connected = s.connected
        answers = s.handle(f)
        if not connected or not f:
            assert answers == [] or f[:1] == bytes([Cmd.CONNECT])
        for a in answers:
            assert 1 <= len(a) <= 8 and a[0] in (0xFF, 0xFE)
            if a[0] == 0xFE:
                assert a[1] in ERR_CODES and a[1] != Err.GENERIC   # GENERIC: the slave's own bug, caught
        assert all(1 <= len(dto) <= 8 for dto in s.event())
    s.memory.ecu_params()   # whatever was written, the ECU's parameter set is one a TOML file could give


def test_the_upper_designs_read_only_the_design_tables():
    from acc_ecu.designs import DESIGN_TABLES
    upper = Path(__file__).resolve().parents[1] / "acc_ecu" / "upper"
    read = {m for f in upper.glob("*.py") for m in re.findall(r"\bparams\.(\w+)", f.read_text())}
    assert read and read <= set(DESIGN_TABLES), read - set(DESIGN_TABLES)


# --- the ECU process on the embedded bus --------------------------------------------------------------------------

class Bench:
    """The embedded bus server and an ECU process (and optionally a scenario run) for a test module."""

    def __init__(self):
        self.procs: list[subprocess.Popen] = []
        srv = self._start([sys.executable, "-m", "embedded_bus", "--host", "127.0.0.1", "--port", "0"])
        self.address = srv.stdout.readline().decode().strip()
        self.spec = BusSpec("embedded", self.address)

    def _start(self, args: list[str]) -> subprocess.Popen:
        p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        self.procs.append(p)
        return p

    def ecu(self, *args: str) -> None:
        ecu = self._start([sys.executable, "-m", "acc_ecu", "-i", "embedded", "-c", self.address, *args])
        assert ecu.stdout.readline().strip() == b"ecu ready"

    def close(self) -> None:
        for p in reversed(self.procs):
            p.terminate()
            p.wait(10)


@pytest.fixture(scope="module")
def bench():
    b = Bench()
    b.ecu()
    yield b
    b.close()


def _xcp_error(fn) -> str:
    from pyxcp.types import XcpResponseError
    with pytest.raises(XcpResponseError) as e:
        fn()
    code = e.value.args[0]
    return str(getattr(code, "name", code))


def test_pyxcp_locked_and_out_of_range_writes_get_the_right_errors(bench):
    with XcpSession(bench.spec, unlock=False) as s:   # pyxcp's own master, its error handling off
        m = s.master
        m.setMta(T_SAFETY.address)
        assert _xcp_error(lambda: m.download(T_SAFETY.encode(1.5))) == "ERR_ACCESS_LOCKED"
        m.cond_unlock("calpag")
        m.setMta(T_SAFETY.address)
        assert _xcp_error(lambda: m.download(T_SAFETY.encode(2.5))) == "ERR_OUT_OF_RANGE"
        assert T_SAFETY.value(m.shortUpload(4, T_SAFETY.address)) == 1.12   # unchanged


def _l_desire_ratio(s: XcpSession) -> float:
    v = s.read(["l_desire_m", "desired_gap_m"])
    return v["l_desire_m"] / v["desired_gap_m"]


def _wait_ratio(s: XcpSession, want: float) -> float:
    """The active t_safety as the ECU's own L_desire shows it, once it reached ``want`` (a tick or two)."""
    for _ in range(50):
        r = _l_desire_ratio(s)
        if abs(r - want) < 1e-3:
            break
        time.sleep(0.01)
    return r


def test_pages_switch_the_active_values_and_copy_restores_the_reference(bench):
    with XcpSession(bench.spec) as s:
        assert s.write("switching.t_safety", "1.6") == 1.6
        assert _wait_ratio(s, 1.6) == pytest.approx(1.6, abs=1e-3)
        assert s.page("reference") == "reference"
        assert _wait_ratio(s, 1.12) == pytest.approx(1.12, abs=1e-3)
        with pytest.raises(UserError, match="reference page, which is read-only"):
            s.write("switching.t_safety", "1.3")
        assert s.page("working") == "working"
        assert _wait_ratio(s, 1.6) == pytest.approx(1.6, abs=1e-3)
        s.restore()
        assert s.read(["switching.t_safety"]) == {"switching.t_safety": 1.12}
        assert _wait_ratio(s, 1.12) == pytest.approx(1.12, abs=1e-3)


def test_a_design_table_write_is_designed_in_the_background_and_swapped_in(network):
    """lqr.r written, then t_safety while the new design is still being made: the ECU ends up on both."""
    from acc_ecu.node import EcuNode
    from acc_ecu.xcp.port import XcpPort
    node = EcuNode(network, EcuParams(), 0.01, design_all_up_front=True)
    port = XcpPort(node, DEV_SECRET, CMD_ID, RES_ID)
    s = port.slave
    s._random = lambda n: bytes(range(1, n + 1))
    _cmd(s, Cmd.CONNECT, 0)
    _unlock(s, 0x01)
    r = LAYOUT.characteristic("lqr.r")
    assert _write(s, r.address, r.encode(4.0)) == b"\xff"
    port.before_tick()
    assert node.params.lqr.r == 4.0 and port.summary()["redesigning"]
    assert _write(s, T_SAFETY.address, T_SAFETY.encode(1.5)) == b"\xff"
    port.before_tick()   # the second write is in effect at once, the design for the first still running
    assert node.params.switching.t_safety == 1.5 and node.stack.designs.params.lqr.r == 8.0
    for _ in range(1000):
        port.before_tick()
        if not port.summary()["redesigning"]:
            break
        time.sleep(0.01)
    assert node.stack.designs.params.lqr.r == 4.0 and node.params.switching.t_safety == 1.5
    port.before_tick()
    assert not port.summary()["redesigning"]   # nothing more to design


def test_cli_read_write_upload_download_page(bench, tmp_path):
    bus = ["-i", "embedded", "-c", bench.address]
    r = acc_hil("xcp", *bus, "read", "switching.t_safety", "mode", "--json")
    assert r.returncode == 0, r.stderr
    assert '"switching.t_safety": 1.12' in r.stdout
    r = acc_hil("xcp", *bus, "write", "switching.t_safety", "1.4")
    assert r.returncode == 0 and "switching.t_safety = 1.4" in r.stdout and "(was 1.12)" in r.stdout
    for bad, why in ((("write", "switching.t_safety", "9"), "out of range [1.0, 2.0]"),
                     (("write", "switching.t_safety", "abc"), "must be a number"),
                     (("write", "mode", "1"), "is a measurement"),
                     (("read", "switching.t_safty"), "did you mean switching.t_safety"),
                     (("write", "switching.t_safety", "1e39"), "does not fit its FLOAT32_IEEE"),
                     (("write", "alqg.grid_points", "99999999999"), "does not fit its SLONG"),
                     (("--xcp-cmd-id", "0x800", "read", "mode"), "0x800 is not an 11-bit CAN id"),
                     (("a2l", "-o", str(tmp_path / "no" / "x.a2l")), "no such directory")):
        args = [*bad[:2], *bus, *bad[2:]] if bad[0].startswith("--") else [*bus, *bad]
        r = acc_hil("xcp", *args)
        assert r.returncode == 2 and why in r.stderr and "Traceback" not in r.stderr, r.stderr
        assert len([l for l in r.stderr.splitlines() if l.startswith("error:")]) == 1
    out = tmp_path / "running.toml"
    r = acc_hil("xcp", *bus, "download", "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert load_params(str(out)).switching.t_safety == 1.4
    assert acc_hil("xcp", *bus, "download", "-o", str(out)).returncode == 2   # exists
    other = tmp_path / "other.toml"
    other.write_text('controller = "pid"\n[switching]\nt_safety = 1.8\n')
    r = acc_hil("xcp", *bus, "upload", str(other))
    assert r.returncode == 0 and "2 parameters written" in r.stdout, r.stdout + r.stderr
    r = acc_hil("xcp", *bus, "page", "--restore")
    assert r.returncode == 0 and "working page" in r.stdout
    r = acc_hil("xcp", *bus, "download", "-o", str(tmp_path / "restored.toml"))
    restored = load_params(str(tmp_path / "restored.toml"))
    assert r.returncode == 0 and restored.switching == EcuParams().switching and restored.controller == "lqr"
    r = acc_hil("params", "diff", str(tmp_path / "restored.toml"), str(tmp_path / "restored.toml"))
    assert r.returncode == 0


def test_cli_wrong_secret_is_one_line_and_exit_2(bench, tmp_path):
    secret = tmp_path / "secret"
    secret.write_text("not the ECU's\n")
    r = acc_hil("xcp", "-i", "embedded", "-c", bench.address, "--xcp-secret-file", str(secret), "write",
                "switching.t_safety", "1.3")
    assert r.returncode == 2 and r.stderr.strip() == (
        "error: the ECU refused the key: the master's XCP secret is not the ECU's "
        "(ACC_HIL_XCP_SECRET or --xcp-secret-file on both sides)"), r.stderr
    with XcpSession(bench.spec) as s:
        assert s.read(["switching.t_safety"])["switching.t_safety"] == 1.12   # nothing written


def test_cli_no_ecu_is_one_line_and_exit_2(tmp_path):
    b = Bench()   # a bus with no ECU on it
    try:
        r = acc_hil("xcp", "-i", "embedded", "-c", b.address, "--timeout", "0.2", "read", "switching.t_safety")
    finally:
        b.close()
    assert r.returncode == 2 and r.stderr.strip().startswith("error: no ECU answers XCP"), r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_cli_measure_writes_mf4_with_units_and_csv(bench, tmp_path):
    from asammdf import MDF
    bus = ["-i", "embedded", "-c", bench.address]
    mf4 = tmp_path / "m.mf4"
    r = acc_hil("xcp", *bus, "measure", "tick", "desired_gap_m", "mode", "--duration", "1", "-o", str(mf4))
    assert r.returncode == 0, r.stderr
    with MDF(mf4) as mdf:
        tick = mdf.get("tick")
        gap = mdf.get("desired_gap_m")
    assert gap.unit == "m" and 0 < len(tick.samples) <= 110
    assert np.all(np.diff(tick.samples) == 1)      # every tick, none lost (however many the host let it run)
    assert np.allclose(np.diff(tick.timestamps), 0.01)
    csv = tmp_path / "m.csv"
    r = acc_hil("xcp", *bus, "measure", "tick", "--duration", "0.3", "--prescaler", "2", "-o", str(csv))
    lines = csv.read_text().splitlines()
    assert r.returncode == 0 and lines[0] == "time_s,tick"
    ticks = [int(float(l.split(",")[1])) for l in lines[1:]]
    assert np.all(np.diff(ticks) == 2)
    assert acc_hil("xcp", *bus, "measure", "tick", "--duration", "1", "-o", str(tmp_path / "m.txt")).returncode == 2


# --- closed loop: pyxcp calibrates the ECU during a real-time run ----------------------------------------------

# Following a lead at 15 m/s; from t = 8 s the lead speeds up to 25 m/s, beyond the set speed (20 m/s), so the gap
# grows until distance control hands back to speed control at L_desire = t_safety * d_desire.
PULL_AWAY = """
name = "test-lead-pulls-away"
duration_s = 22.0
[ego]
initial_speed_mps = 15.0
set_speed_mps = 20.0
time_gap_s = 1.5
engaged = true
[[targets]]
initial_gap_m = 27.5
lane = 0
speed_t_s = [0.0, 8.0, 11.0]
speed_mps = [15.0, 15.0, 25.0]
[sensors]
noise = false
seed = 1
"""


@pytest.fixture(scope="module")
def closed_loop(tmp_path_factory):
    """A real-time run with pyxcp attached: t_safety written to 1.9 before the lead pulls away, DAQ for 5 s."""
    from calibration.xcp import measure as measuring
    out = tmp_path_factory.mktemp("xcp-run")
    scenario = out / "pull-away.toml"
    scenario.write_text(PULL_AWAY)
    run = subprocess.Popen([sys.executable, "-m", "calibration", "run", "--scenario", str(scenario), "--out",
                            str(out / "run"), "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = run.stderr.readline()
    assert line.startswith("bus: "), line
    spec = BusSpec("embedded", line.split("-c ")[1].split()[0])
    result = {}
    try:
        with XcpSession(spec, timeout_s=2.0) as s:
            result["read"] = s.read(["switching.t_safety"])["switching.t_safety"]
            with pytest.raises(UserError, match="out of range"):
                s.write("switching.t_safety", "2.5")
            result["after_refused"] = s.read(["switching.t_safety"])["switching.t_safety"]
            result["written"] = s.write("switching.t_safety", "1.9")
            result["written_at"] = time.time()
        result["daq"] = measuring.measure({"spec": spec, "timeout_s": 2.0}, LAYOUT,
                                          ["tick", "mode", "accel_request_mps2", "desired_gap_m"], 5.0)
        run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
    # the run's own trace: every frame on the bus, the XCP ones included, in bus order
    result["frames"] = [(m.arbitration_id, bytes(m.data), m.timestamp) for m in can.BLFReader(out / "run" / "trace.blf")]
    result["returncode"] = run.returncode
    result["overruns"] = json.loads((out / "run" / "ecu_stats.json").read_text())["tick"]["overruns"]
    return result


def test_pyxcp_reads_and_writes_t_safety_during_a_run(closed_loop):
    assert closed_loop["read"] == 1.12
    assert closed_loop["after_refused"] == 1.12
    assert closed_loop["written"] == 1.9
    assert closed_loop["returncode"] == 0


def test_the_written_t_safety_moves_the_hand_back_to_speed_control(closed_loop, network):
    status, radar = network.frame_id("ACC_STATUS"), network.frame_id("RADAR_OBJ_1")
    gap, mode, at = None, None, None
    for frame_id, data, t in closed_loop["frames"]:
        if frame_id == radar:
            gap = network.db.decode_message(frame_id, data)["Range"]
        elif frame_id == status:
            s = network.db.decode_message(frame_id, data, decode_choices=False)
            if mode == 3 and s["Mode"] == 2 and t > closed_loop["written_at"]:
                at = gap / s["DesiredGap"]
                break
            mode = s["Mode"]
    assert at is not None, "distance control never handed back"
    assert at == pytest.approx(1.9, abs=0.05)   # the default 1.12 would hand back at 1.12 d_desire


def test_daq_at_the_tick_matches_what_the_ecu_sent(closed_loop, network):
    times, rows, items, interrupted = closed_loop["daq"]
    assert interrupted is None
    ticks = rows[:, 0]
    assert np.all(np.diff(ticks) == 1)   # a sample of every tick the ECU ran, none lost or twice
    # 5 s at 10 ms: 500 +- 2, less the slots an overrun made the ECU skip (0 on an unloaded host)
    assert 498 - closed_loop["overruns"] <= len(times) <= 502
    assert np.allclose(np.diff(times), 0.01)
    # A tick sends ACC_THROTTLE first, ACC_STATUS when due, then its DTOs, the first stamped with the tick's time:
    # the DAQ sample of the tick an ACC_STATUS was sent in is the first DTO after it, before the next ACC_THROTTLE.
    status, throttle = network.frame_id("ACC_STATUS"), network.frame_id("ACC_THROTTLE")
    sample_at = {round(row[0] * 10_000): row[1:] for row in rows}   # pyxcp's times start at 0: key by the tick
    matched = 0
    frames = closed_loop["frames"]
    for k, (frame_id, data, _t) in enumerate(frames):
        if frame_id != status:
            continue
        dto = None
        for i, d, _ in frames[k + 1:k + 40]:
            if i == throttle:
                break
            if i == RES_ID and d[0] == 0:
                dto = d
                break
        row = None if dto is None else sample_at.get(struct.unpack("<I", dto[1:5])[0])
        if row is None:
            continue
        s = network.db.decode_message(frame_id, data, decode_choices=False)
        assert row[0] == s["Mode"]
        assert row[1] == pytest.approx(s["AccelRequest"], abs=0.0051)
        assert row[2] == pytest.approx(s["DesiredGap"], abs=0.051)
        matched += 1
    assert matched >= 240   # ACC_STATUS every 20 ms: about 250 in 5 s


def test_the_xcp_dbc_names_the_frames_and_keeps_clear_of_the_network():
    import cantools
    from dbc import DEFAULT_DBC
    db = cantools.database.load_file(Path(DEFAULT_DBC).with_name("xcp.dbc"), strict=True)
    ids = {m.name: m.frame_id for m in db.messages}
    assert ids == {"XCP_CMD": CMD_ID, "XCP_RES": RES_ID}
    assert not {CMD_ID, RES_ID} & {m.frame_id for m in Network.load().db.messages}
    assert {int(v) for v in db.get_message_by_name("XCP_CMD").signals[0].choices} == {int(c) for c in Cmd}


def test_acc_hil_run_passes_the_xcp_ids_and_secret_to_its_ecu(tmp_path):
    scenario = tmp_path / "short.toml"
    scenario.write_text(PULL_AWAY.replace("duration_s = 22.0", "duration_s = 6.0"))
    secret = tmp_path / "secret"
    secret.write_text("bench 7 only\n")
    run = subprocess.Popen([sys.executable, "-m", "calibration", "run", "--scenario", str(scenario), "--out",
                            str(tmp_path / "run"), "--json", "--xcp-cmd-id", "0x6E0", "--xcp-res-id", "0x6E1",
                            "--xcp-secret-file", str(secret)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True)
    try:
        spec = BusSpec("embedded", run.stderr.readline().split("-c ")[1].split()[0])
        with XcpSession(spec, cmd_id=0x6E0, res_id=0x6E1, secret_file=str(secret)) as s:
            assert s.write("switching.t_safety", "1.3") == 1.3
        with pytest.raises(UserError, match="the ECU refused the key"):
            with XcpSession(spec, cmd_id=0x6E0, res_id=0x6E1):   # the development secret
                pass
        with pytest.raises(UserError, match="no ECU answers XCP"):
            with XcpSession(spec, timeout_s=0.3, secret_file=str(secret)):   # the default ids
                pass
        run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 0
