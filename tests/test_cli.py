"""Bad input at the command line: one line saying what is wrong, non-zero exit, no traceback, no files."""

from __future__ import annotations

import json
import socket
from pathlib import Path

import pytest

from conftest import acc_hil


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _refused(r, *needles):
    assert r.returncode != 0
    assert "Traceback" not in r.stderr
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    err = [l for l in lines if l.startswith("error:") or l.startswith("Error:")]
    assert len(err) == 1, r.stderr
    for n in needles:
        assert n in err[0], err[0]


def test_lists_the_built_in_scenarios():
    r = acc_hil("scenarios")
    assert r.returncode == 0
    lines = r.stdout.splitlines()
    assert len(lines) >= 15 and any(l.startswith("lead-brakes-to-stop-40kph ") for l in lines)


@pytest.mark.parametrize("args, needles", [
    (["--scenario", "no-such-scenario"], ["unknown scenario 'no-such-scenario'", "acc-hil scenarios"]),
    (["--tick-ms", "25"], ["--tick-ms", "25"]),
    (["--tick-ms", "5"], ["--tick-ms"]),
    (["--controller", "fuzzy"], ["controller", "fuzzy"]),
    (["-i", "socketcan"], ["--sil runs in one process without a bus"]),
])
def test_bad_options(tmp_path, args, needles):
    out = tmp_path / "out"
    r = acc_hil("run", "--sil", *args, "--out", str(out))
    _refused(r, *needles)
    assert not out.exists()


def test_malformed_scenario_and_out_of_range_value(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nduration_s = 5.0\n[ego]\ninitial_speed_mps = -3.0\nset_speed_mps = 10.0\ntime_gap_s = 1.5\n')
    r = acc_hil("run", "--sil", "--scenario", str(bad), "--out", str(tmp_path / "o"))
    _refused(r, "ego.initial_speed_mps", "out of range")
    bad.write_text("name = \n")
    r = acc_hil("run", "--sil", "--scenario", str(bad), "--out", str(tmp_path / "o"))
    _refused(r, "malformed TOML", str(bad))
    assert not (tmp_path / "o").exists()


def test_out_of_range_calibration_parameter(tmp_path):
    cal = tmp_path / "cal.toml"
    cal.write_text("[limits]\na_max_mps2 = 9.0\n")
    r = acc_hil("run", "--sil", "--params", str(cal), "--out", str(tmp_path / "o"))
    _refused(r, "limits.a_max_mps2", "out of range")
    assert not (tmp_path / "o").exists()


def test_malformed_dbc(tmp_path):
    dbc = tmp_path / "bad.dbc"
    dbc.write_text("VERSION \"\"\nBO_ 256 X: 8 A\n SG_ oops\n")
    r = acc_hil("run", "--sil", "--dbc", str(dbc), "--out", str(tmp_path / "o"))
    _refused(r, str(dbc))
    assert not (tmp_path / "o").exists()


def test_unknown_interface(tmp_path):
    r = acc_hil("run", "-i", "nosuchbus", "--out", str(tmp_path / "o"))
    _refused(r, "unknown CAN interface 'nosuchbus'")
    assert not (tmp_path / "o").exists()


def test_output_folder_that_cannot_be_made(tmp_path):
    (tmp_path / "file").write_text("")
    r = acc_hil("run", "--sil", "--scenario", "cruise-30kph", "--out", str(tmp_path / "file" / "o"))
    _refused(r, "cannot create the output folder")


def test_unreachable_bus_names_interface_and_channel(tmp_path):
    channel = f"127.0.0.1:{_free_port()}"
    r = acc_hil("run", "-i", "embedded", "-c", channel, "--scenario", "cruise-30kph", "--out", str(tmp_path / "o"),
                timeout=60)
    _refused(r, "cannot open CAN bus", "'embedded'", channel)
    assert not (tmp_path / "o").exists()


def test_socketcan_without_the_kernel_module_is_a_clear_error(tmp_path):
    r = acc_hil("run", "-i", "socketcan", "-c", "vcan0", "--out", str(tmp_path / "o"), timeout=60)
    if r.returncode == 0:
        pytest.skip("this machine has a working vcan0")
    _refused(r, "'socketcan'", "'vcan0'")


def test_ecu_and_simulator_processes_refuse_without_a_bus():
    for module in ("acc_ecu", "vehicle_sim"):
        import subprocess
        import sys
        r = subprocess.run([sys.executable, "-m", module, "-i", "embedded"], capture_output=True, text=True, timeout=60)
        _refused(r, "acc-hil bus")


def test_python_can_environment_config_chooses_the_interface(tmp_path):
    import os
    import subprocess
    import sys
    env = dict(os.environ, CAN_INTERFACE="socketcan", CAN_CHANNEL="vcan0")
    r = subprocess.run([sys.executable, "-m", "calibration", "run", "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=60, env=env)
    if r.returncode == 0:
        pytest.skip("this machine has a working vcan0")
    _refused(r, "'socketcan'", "'vcan0'")


@pytest.mark.parametrize("what", ["scenario", "params", "vehicle"])
def test_a_file_that_is_not_utf8_is_one_error_line(tmp_path, what):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b'name = "caf\xe9"\n')  # Latin-1, not UTF-8
    r = acc_hil("run", "--sil", f"--{what}", str(bad), "--out", str(tmp_path / "o"))
    _refused(r, str(bad), "not UTF-8", "0xe9")
    assert r.returncode == 2 and not (tmp_path / "o").exists()


@pytest.mark.parametrize("content", [b"\x00\x01\x02garbage\xff\xfe" * 50, b'VERSION "x\x00"\nBO_ 1 A: 8 B\n', b""])
def test_a_dbc_that_is_binary_or_holds_nul_bytes_is_one_error_line(tmp_path, content):
    dbc = tmp_path / "bad.dbc"
    dbc.write_bytes(content)
    r = acc_hil("run", "--sil", "--dbc", str(dbc), "--out", str(tmp_path / "o"))
    _refused(r, str(dbc))
    assert r.returncode == 2 and not (tmp_path / "o").exists()
    assert all(c.isascii() for c in r.stderr)  # the file's bytes are escaped, not echoed


MINIMAL = 'name = {name}\nduration_s = 1.0\n[ego]\ninitial_speed_mps = 5.0\nset_speed_mps = 5.0\ntime_gap_s = 1.5\n'


def test_a_control_character_in_a_scenario_string_is_refused(tmp_path):
    sc = tmp_path / "s.toml"
    sc.write_text(MINIMAL.format(name='"a\\u0000b"'))
    r = acc_hil("run", "--sil", "--scenario", str(sc), "--out", str(tmp_path / "o"))
    _refused(r, "'name'", "U+0000")


def test_a_scenario_name_is_data_never_a_path(tmp_path):
    sc = tmp_path / "s.toml"
    sc.write_text(MINIMAL.format(name='"../../escape/../x y"'))
    r = acc_hil("run", "--sil", "--scenario", str(sc), "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = Path(json.loads(r.stdout)["out_dir"])
    assert out.parent == Path("runs") and "/" not in out.name and ".." not in out.name
    assert (tmp_path / out / "summary.json").exists() and not (tmp_path.parent / "escape").exists()


FAULTED = MINIMAL.format(name='"faulted"').replace("duration_s = 1.0", "duration_s = 4.0") + (
    '[[faults]]\nkind = "lost"\nframe = "RADAR_OBJ_1"\nat_s = 2.0\n')


def test_a_scenario_may_inject_faults_in_sil_and_they_do_not_fail_the_run(tmp_path):
    sc = tmp_path / "f.toml"
    sc.write_text(FAULTED)
    r = acc_hil("run", "--sil", "--scenario", str(sc), "--out", str(tmp_path / "o"), "--json")
    assert r.returncode == 0, r.stderr
    faults = json.loads(r.stdout)["faults"]
    assert faults and all(f["injected"] for f in faults) and faults[0]["source"] == "RADAR"
    r = acc_hil("run", "--scenario", str(sc), "--out", str(tmp_path / "rt"))
    _refused(r, "SIL only", "--sil")
    assert not (tmp_path / "rt").exists()


def test_an_uninjected_fault_fails_the_run_with_exit_status_1(tmp_path):
    """A calibration whose brake check the brake's own lag cannot meet faults by itself when the car brakes:
    the run completes, says so, and exits 1."""
    cal = tmp_path / "cal.toml"
    cal.write_text("[plausibility]\nbrake_response_share = 0.95\nbrake_response_s = 0.1\n")
    r = acc_hil("run", "--sil", "--scenario", "lead-brakes-to-stop-30kph", "--params", str(cal),
                "--out", str(tmp_path / "o"))
    assert r.returncode == 1, r.stderr
    assert "failed:" in r.stderr and "ECU fault" in r.stderr
    assert (tmp_path / "o" / "summary.json").exists()
