"""Calibration sessions: the optimisers on functions with known minima, the knobs' bounds, and whole sessions
as a user runs them (real processes, real SIL, real files): bad input, trade-off picks, determinism for any
number of workers, Ctrl-C and resume, and the two acceptance comparisons (fuzzy-PID from bad gains,
ALQG against LQR)."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from acc_ecu.params import EcuParams, load_params
from calibration import paramset
from calibration.session import descent, pso, sweep
from calibration.session.experiments import Job, run
from calibration.session.space import knob
from calibration.session.steps import StepSpec
from calibration.session.targets import Settings, degenerate_alqg, step_fitness
from conftest import acc_hil
from hilbase.errors import UserError
from vehicle_sim import scenario as scenarios
from vehicle_sim.vehicle import VehicleParams

ROOT = Path(__file__).resolve().parents[1]


def short(tmp_path: Path, name: str, duration_s: float) -> str:
    """A built-in scenario cut to ``duration_s``, as a file (the sessions take names or paths)."""
    text = (ROOT / "vehicle_sim" / "scenarios" / f"{name}.toml").read_text()
    lines = [f"duration_s = {duration_s}" if l.startswith("duration_s") else l for l in text.splitlines()]
    path = tmp_path / f"{name}-{duration_s:g}s.toml"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def _drive(gen, f, batches: int = 10_000):
    """Run an ask/tell optimiser on a plain function for at most ``batches`` batches; every point it asked
    for, in order."""
    asked = []
    try:
        batch = next(gen)
        for _ in range(batches):
            asked += [tuple(p) for p in batch]
            batch = gen.send([f(p) for p in batch])
    except StopIteration:
        pass
    return asked


# ---- optimisers -----------------------------------------------------------------------------------------------

def sphere(p):
    return sum((x - 0.3) ** 2 for x in p)


def test_pso_is_deterministic_per_seed_and_closes_in_on_the_minimum():
    a = _drive(pso.pso(3, 25, seed=7), sphere, 25)
    b = _drive(pso.pso(3, 25, seed=7), sphere, 25)
    c = _drive(pso.pso(3, 25, seed=8), sphere, 25)
    assert a == b and a != c
    assert all(0.0 <= x <= 1.0 for p in a for x in p)
    first, last = min(map(sphere, a[:10])), min(map(sphere, a))
    assert last < 1e-3 < first


def test_pso_inertia_decreases_from_start_to_end():
    """With no pull (c1 = c2 = 0) the speed only decays by the inertia weight: |v_k| / |v_k-1| = w_k."""
    st = pso.PsoSettings(particles=1, cognitive=0.0, social=0.0, max_speed=1e-3)
    xs = [p[0] for p in _drive(pso.pso(1, 6, seed=3, settings=st, start=[0.5]), sphere, 6)]
    steps = [b - a for a, b in zip(xs, xs[1:])]
    ratios = [b / a for a, b in zip(steps, steps[1:])]
    assert ratios == pytest.approx([0.8, 0.7, 0.6, 0.5], abs=1e-9)  # w: 0.9 -> 0.4 over the 6 iterations


def test_descent_finds_the_box_minimum_never_asks_twice_and_skips_infeasible_points():
    target = (0.8, 0.1)

    def f(p):
        return None if p[0] + p[1] > 1.2 else (p[0] - target[0]) ** 2 + (p[1] - target[1]) ** 2

    asked = _drive(descent.descend([0.5, 0.5], [0, 0], min_step=1 / 256), f)
    assert len(asked) == len(set(asked))
    best = min((p for p in asked if f(p) is not None), key=f)
    assert best == pytest.approx(target, abs=1 / 128)


def test_descent_tries_every_other_value_of_a_choice_axis():
    asked = _drive(descent.descend([0.5, 0.25], [0, 2]), lambda p: p[0] + (0.0 if p[1] > 0.5 else 1.0))
    assert any(p[1] == 0.75 for p in asked)


def test_a_budget_counts_feasible_evaluations_only_and_a_cut_batch_still_feeds_the_swarm():
    """A swarm of 4 with a budget of 6 and a third of the space infeasible: the last batch is cut, the
    swarm gets None for what was not evaluated, and exactly 6 feasible points are evaluated."""
    from calibration.session.budget import budgeted
    asked = _drive(budgeted(pso.pso(2, 2, seed=1, settings=pso.PsoSettings(particles=4)), 6),
                   lambda p: None if p[0] > 0.66 else sphere(p))
    assert sum(p[0] <= 0.66 for p in asked) == 6


def test_the_pick_is_the_knee_of_the_pareto_front_or_the_weighted_best():
    a = [10, 8, 8, 4, 4, 2]
    b = [0.16, 0.17, 0.30, 0.34, 0.40, 0.90]
    assert sweep.pareto(a, b) == [5, 3, 1, 0]
    assert sweep.pick(a, b) == 3  # normalised over the front: a + b = 1.0, 0.49, 0.76, 1.0
    assert sweep.pick(a, b, weight=1.0) == 5  # only the first cost counts
    assert sweep.pick(a, b, weight=0.0) == 0


# ---- knobs and parameter sets ---------------------------------------------------------------------------------

def test_knobs_live_within_declared_ranges():
    k = knob("throttle.k_fe", 0.1, 20.0, log=True)
    assert k.value(0.0) == 0.1 and k.value(1.0) == 20.0 and k.value(0.5) == pytest.approx(math.sqrt(2.0), rel=1e-3)
    assert k.value(k.unit(3.3)) == 3.3
    with pytest.raises(UserError, match=r"outside its declared range \[0.01, 100.0\] s\^2/m"):
        knob("throttle.k_fe", 0.001, 5.0)
    with pytest.raises(UserError, match="unknown parameter 'throttle.k_fx'"):
        knob("throttle.k_fx")
    with pytest.raises(UserError, match="unknown parameter"):
        knob("throttle")
    assert knob("alqg.estimator").choices == (False, True)


def test_an_overlay_holds_only_what_changed_and_loads_back_over_its_base(tmp_path):
    base = paramset.apply(EcuParams(), {"lqr.r": 5.0, "switching.t_safety": 1.3})
    new = paramset.apply(base, {"switching.t_safety": 1.5, "throttle.k_fe": 3.0})
    text = paramset.overlay_toml(base, new, "made by a test")
    doc = tomllib.loads(text)
    assert doc == {"switching": {"t_safety": 1.5}, "throttle": {"k_fe": 3.0}}
    (tmp_path / "base.toml").write_text("[lqr]\nr = 5.0\n[switching]\nt_safety = 1.3\n")
    (tmp_path / "over.toml").write_text(text)
    assert paramset.merge_files(tmp_path / "base.toml", tmp_path / "over.toml") == new
    assert [r["key"] for r in paramset.diff(base, new)] == ["switching.t_safety", "throttle.k_fe"]


def test_params_diff_and_merge_commands(tmp_path):
    (tmp_path / "a.toml").write_text("[lqr]\nr = 5.0\n")
    (tmp_path / "b.toml").write_text("[lqr]\nr = 6.0\n[switching]\nt_safety = 1.5\n")
    r = acc_hil("params", "diff", str(tmp_path / "a.toml"), str(tmp_path / "b.toml"))
    assert r.returncode == 0, r.stderr
    assert "lqr.r" in r.stdout and "5.0 -> 6.0" in r.stdout and "s^4/m^2" in r.stdout and "switching.t_safety" in r.stdout
    out = tmp_path / "m.toml"
    r = acc_hil("params", "merge", str(tmp_path / "a.toml"), str(tmp_path / "b.toml"), "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert load_params(str(out)).switching.t_safety == 1.5 and load_params(str(out)).lqr.r == 6.0
    (tmp_path / "bad.toml").write_text("[lqr]\nr = -1.0\n")
    r = acc_hil("params", "merge", str(tmp_path / "a.toml"), str(tmp_path / "bad.toml"), "-o", str(tmp_path / "x.toml"))
    assert r.returncode == 2 and "lqr.r" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x.toml").exists()


def test_session_settings_go_through_the_schema_every_file_does():
    from hilbase.params import from_mapping
    s = from_mapping(Settings, {"target": "lqr", "budget": 3, "scenarios": ["a", "b"], "speeds_kph": [40, 80]})
    assert s.scenarios == ("a", "b") and s.speeds_kph == (40.0, 80.0)
    with pytest.raises(UserError, match=r"'budget' = 0 is out of range"):
        from_mapping(Settings, {"target": "lqr", "budget": 0})
    with pytest.raises(UserError, match="unknown key 'budgte'"):
        from_mapping(Settings, {"target": "lqr", "budgte": 3})


# ---- ALQG contains LQR ----------------------------------------------------------------------------------------

def test_alqg_with_point_boxes_and_no_filter_is_lqr_bit_for_bit(tmp_path):
    sc = scenarios.load(short(tmp_path, "cut-in-50kph-lead-40kph", 12.0))
    common = dict(vehicle=VehicleParams(), tick_s=0.01, scenario=sc)
    lqr = run(Job(params=EcuParams(controller="lqr"), **common))
    alqg = run(Job(params=degenerate_alqg(EcuParams()), **common))
    full = run(Job(params=EcuParams(controller="alqg"), **common))
    assert lqr == alqg
    assert full["ms_d_err_m2"] != lqr["ms_d_err_m2"]  # the rules and the filter do change it


def test_a_candidate_the_ecu_refuses_to_build_is_refused_not_a_crash(tmp_path):
    """A box that cannot meet the sum constraint is found only when ALQG designs: the job says so."""
    p = paramset.apply(EcuParams(controller="alqg"), {"alqg.sum_min_fraction": 1.0, "alqg.nominal_hi": 1.0})
    r = run(Job(params=p, vehicle=VehicleParams(), tick_s=0.01,
                scenario=scenarios.load(short(tmp_path, "cut-in-50kph-lead-40kph", 6.0))))
    assert "sum constraint" in r["refused"]


# ---- sessions from the command line ---------------------------------------------------------------------------

def _refused(r, *needles):
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    err = [l for l in r.stderr.splitlines() if l.startswith("error:")]
    assert len(err) == 1, r.stderr
    for n in needles:
        assert n in err[0], err[0]


@pytest.mark.parametrize("args, needles", [
    (["no-such-target"], ["No such command 'no-such-target'"]),
    (["t-safety", "--budget", "0"], ["--budget", "at least one evaluation"]),
    (["t-safety", "--bounds", "switching.t_safety=0.5:1.5"], ["outside its declared range", "[1.0, 2.0]"]),
    (["t-safety", "--bounds", "switching.t_safetx=1.0:1.5"], ["not a knob of 't-safety'"]),
    (["t-safety", "--bounds", "switching.t_safety=1.5"], ["expected KEY=LO:HI"]),
    (["lqr", "--scenario", "no-such-scenario"], ["unknown scenario 'no-such-scenario'"]),
    (["lqr", "--w-d-err", "-1"], ["'--w-d-err' = -1.0 is out of range"]),
    (["lqr", "--bounds", "lqr.r=0.1:1"], ["breaks the target's constraints", "sum constraint"]),
    (["alqg", "--bounds", "alqg.estimator=0:1"], ["a choice among False, True"]),
    (["alqg", "--bounds", "alqg.r6_strength=0:3"], ["outside its declared range [0.0, 2.0]"]),
    (["alqg", "--budget", "5", "--lqr-budget", "8"], ["--lqr-budget 8 is above --budget 5"]),
    (["fuzzy-pid", "--speed-kph", "500"], ["'--speed-kph[0]' = 500.0 is out of range"]),
])
def test_bad_session_input_is_one_error_line_and_writes_nothing(tmp_path, args, needles):
    out = tmp_path / "session"
    r = acc_hil("calibrate", *args, "--out", str(out))
    _refused(r, *needles)
    assert not out.exists()


def test_an_unwritable_out_or_a_folder_that_is_no_session_is_refused(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    sc = short(tmp_path, "cut-out-40kph-to-50kph", 12.0)
    _refused(acc_hil("calibrate", "t-safety", "--scenario", sc, "--budget", "2", "--out", str(blocker / "s")),
             "cannot write the session folder")
    _refused(acc_hil("calibrate", "t-safety", "--resume", str(tmp_path)), "no session.json there")
    _refused(acc_hil("calibrate", "t-safety", "--resume", str(tmp_path), "--budget", "3"), "drop --budget")


def _session(out: Path) -> dict:
    return json.loads((out / "session.json").read_text())


def _calibrated(out: Path) -> dict:
    doc = tomllib.loads((out / "calibrated.toml").read_text())
    doc.pop("source")
    return doc


@pytest.mark.parametrize("target, key, scenario", [
    ("t-safety", "switching.t_safety", "lead-sinusoidal-set-speed-77kph"),
    ("buffer-zone", "switching.buffer_mps2", "lead-sinusoidal-noisy"),
])
def test_sweeps_draw_their_trade_off_and_pick_inside_the_declared_range(tmp_path, target, key, scenario):
    out = tmp_path / target
    sc = short(tmp_path, scenario, 25.0)
    r = acc_hil("calibrate", target, "--scenario", sc, "--validation", short(tmp_path, "cut-in-50kph-lead-40kph", 8.0),
                "--budget", "4", "--out", str(out), "--json", timeout=600)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    doc = _session(out)
    assert doc["complete"] and len([e for e in doc["evaluations"] if e["phase"] == "search"]) == 4
    picked = doc["evaluations"][doc["best"]]["values"][key]
    k = knob(key)
    assert k.lo <= picked <= k.hi
    png = (out / "tradeoff.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "http://" not in html and "https://" not in html
    assert "held out" in html and "tuning" in html
    # calibrated.toml is what was picked, and --params loads it
    table, name = key.split(".")
    cal = load_params(str(out / "calibrated.toml"))
    assert getattr(getattr(cal, table), name) == picked
    assert cal.source.startswith(f"acc-hil calibrate {target} session")
    assert summary["fitness_after"] == doc["evaluations"][doc["best"]]["fitness"]


def test_the_same_seed_gives_the_same_session_for_one_worker_or_two(tmp_path):
    runs = []
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        r = acc_hil("calibrate", "fuzzy-pid", "--speed-kph", "40", "--speed-kph", "80", "--particles", "4",
                    "--budget", "8", "--seed", "5", "--no-identify", "--validation", short(tmp_path, "cruise-50kph", 5.0),
                    "--workers", str(workers), "--out", str(out), timeout=600)
        assert r.returncode == 0, r.stderr
        runs.append(out)
    a, b = (_session(o) for o in runs)
    assert [(e["values"], e["fitness"]) for e in a["evaluations"]] == \
           [(e["values"], e["fitness"]) for e in b["evaluations"]]
    assert _calibrated(runs[0]) == _calibrated(runs[1])
    assert len({json.dumps(e["values"]) for e in a["evaluations"][1:]}) == 8  # a swarm, not one point


def _interrupt_after(args: list[str], out: Path, evaluations: int) -> subprocess.CompletedProcess:
    """Start a session, send it Ctrl-C (SIGINT) once ``evaluations`` are recorded, wait for it."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen([sys.executable, "-m", "calibration", *args, "--out", str(out)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and p.poll() is None:
        try:
            if len(_session(out)["evaluations"]) >= evaluations:
                break
        except (FileNotFoundError, json.JSONDecodeError):
            pass
        time.sleep(0.05)
    p.send_signal(signal.SIGINT)
    stdout, stderr = p.communicate(timeout=300)
    return subprocess.CompletedProcess(p.args, p.returncode, stdout, stderr)


def test_an_interrupted_session_keeps_its_best_and_resumes_to_the_uninterrupted_result(tmp_path):
    sc = short(tmp_path, "cut-in-50kph-lead-40kph", 10.0)
    args = ["calibrate", "lqr", "--scenario", sc, "--validation", sc, "--budget", "7", "--seed", "3"]
    whole = tmp_path / "whole"
    r = acc_hil(*args, "--out", str(whole), timeout=600)
    assert r.returncode == 0, r.stderr
    cut = tmp_path / "cut"
    r = _interrupt_after(args, cut, 3)
    assert r.returncode == 130, r.stderr
    assert f"--resume {cut}" in r.stderr and "Traceback" not in r.stderr
    partial = _session(cut)
    assert not partial["complete"] and 1 <= len(partial["evaluations"]) < 8
    assert (cut / "calibrated.toml").exists()  # the best so far
    r = acc_hil("calibrate", "lqr", "--resume", str(cut), timeout=600)
    assert r.returncode == 0, r.stderr
    a, b = _session(whole), _session(cut)
    assert b["complete"]
    assert [(e["values"], e["fitness"]) for e in a["evaluations"]] == \
           [(e["values"], e["fitness"]) for e in b["evaluations"]]
    assert _calibrated(whole) == _calibrated(cut)


def test_calibrated_alqg_never_scores_worse_than_calibrated_lqr_on_the_tuning_set(tmp_path):
    sc = short(tmp_path, "lead-sinusoidal-noisy", 15.0)
    common = ["--scenario", sc, "--validation", short(tmp_path, "cut-in-40kph-lead-30kph", 12.0), "--seed", "2"]
    r = acc_hil("calibrate", "lqr", *common, "--budget", "6", "--out", str(tmp_path / "lqr"), "--json", timeout=600)
    assert r.returncode == 0, r.stderr
    lqr = json.loads(r.stdout)
    r = acc_hil("calibrate", "alqg", *common, "--budget", "12", "--lqr-budget", "6", "--out", str(tmp_path / "alqg"),
                "--json", timeout=900)
    assert r.returncode == 0, r.stderr
    alqg = json.loads(r.stdout)
    assert alqg["fitness_after"] <= lqr["fitness_after"]
    # phase 1 is the lqr session itself, on ALQG reduced to LQR: the same points, the same fitness
    a = [e for e in _session(tmp_path / "alqg")["evaluations"] if e["phase"] == "search"][:6]
    b = [e for e in _session(tmp_path / "lqr")["evaluations"] if e["phase"] == "search"]
    assert [e["fitness"] for e in a] == [e["fitness"] for e in b]
    assert [{k: e["values"][k] for k in e["values"] if k.startswith("lqr.")} for e in a] == [e["values"] for e in b]
    html = (tmp_path / "alqg" / "report.html").read_text()
    assert "<b>lqr</b>" in html and "held out" in html  # both on scenarios the session did not tune on


def test_fuzzy_pid_from_bad_gains_beats_the_defaults_on_its_fitness(tmp_path):
    """The report's own Ziegler-Nichols factors (k_p in [0.3, 0.7] K_u, k_i up to K_u / (0.25 T_u)) with every
    fuzzy gain at its top: the loop near its stability limit. The session tunes factors and gains back."""
    bad = tmp_path / "bad.toml"
    bad.write_text("[throttle]\nzn_kp_min = 0.3\nzn_kp_max = 0.7\nzn_ti_max_tu = 1.0\nzn_ti_min_tu = 0.25\n"
                   "k_fe = 20.0\nk_fec = 0.005\nk_fp = 2.0\nk_fi = 2.0\n")
    out = tmp_path / "fuzzy"
    r = acc_hil("calibrate", "fuzzy-pid", "--zn", "--params", str(bad), "--speed-kph", "40", "--speed-kph", "80",
                "--budget", "100", "--validation", short(tmp_path, "cruise-50kph", 10.0),
                "--out", str(out), "--json", timeout=900)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    cal = paramset.merge_files(bad, out / "calibrated.toml")  # calibrated.toml holds what changed from bad.toml
    settings = Settings(target="fuzzy-pid", speeds_kph=(40.0, 80.0))
    steps = [StepSpec(speed_kph=v, noise=True) for v in settings.speeds_kph]

    def fitness(p: EcuParams) -> float:
        p = dataclasses.replace(p, throttle=dataclasses.replace(p.throttle, ku_pct_per_mps2=cal.throttle.ku_pct_per_mps2,
                                                                tu_s=cal.throttle.tu_s))
        return step_fitness(settings, [run(Job(params=p, vehicle=VehicleParams(), tick_s=0.01, step=st)) for st in steps])

    defaults = fitness(EcuParams())
    assert s["fitness_before"] > defaults  # the bad gains are bad
    assert s["fitness_after"] == pytest.approx(fitness(cal), rel=1e-9)  # calibrated.toml is what was evaluated
    assert s["fitness_after"] < defaults
