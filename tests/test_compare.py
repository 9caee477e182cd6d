"""`acc-hil compare`: same scenarios and seeds for every controller, one table, overlay figures."""

from __future__ import annotations

import json

from conftest import acc_hil
from test_cli import _refused

KEYS = {"scenario", "controller", "rms_distance_error_m", "max_abs_distance_error_m", "rms_rel_speed_mps",
        "peak_accel_mps2", "peak_accel_g", "jerk_p95_mps3", "mode_switches", "collision",
        "compute_p50_ms", "compute_p99_ms"}


def test_compare_writes_table_json_and_one_figure_per_variant(tmp_path):
    out = tmp_path / "cmp"
    r = acc_hil("compare", "--controllers", "lqr", "--scenario", "cut-out-30kph-to-40kph", "--noise", "both",
                "--out", str(out), "--json", timeout=120)
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)
    assert [row["scenario"] for row in rows] == ["cut-out-30kph-to-40kph [noise on]",
                                                  "cut-out-30kph-to-40kph [noise off]"]
    assert all(KEYS <= set(row) for row in rows)
    on, off = rows
    assert on["peak_accel_g"] == on["peak_accel_mps2"] / 9.80665
    assert on["jerk_p95_mps3"] > off["jerk_p95_mps3"]  # noise shows in comfort, same seed otherwise
    assert json.loads((out / "comparison.json").read_text()) == rows
    md = (out / "comparison.md").read_text()
    assert md.count("| lqr |") == 2 and "### cut-out-30kph-to-40kph [noise off]" in md
    assert sorted(p.name for p in out.glob("*.png")) == ["compare_cut-out-30kph-to-40kph_noise-off.png",
                                                         "compare_cut-out-30kph-to-40kph_noise-on.png"]


def test_compare_refuses_unknown_controller_and_scenario(tmp_path):
    r = acc_hil("compare", "--controllers", "lqr,fuzzy", "--out", str(tmp_path / "o"))
    _refused(r, "unknown controller 'fuzzy'")
    r = acc_hil("compare", "--scenario", "nope", "--out", str(tmp_path / "o"))
    _refused(r, "unknown scenario 'nope'")
    assert not (tmp_path / "o").exists()
