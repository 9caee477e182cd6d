"""Bad input at the command line: one line saying what is wrong, non-zero exit, no traceback, no files."""

from __future__ import annotations

import socket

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
