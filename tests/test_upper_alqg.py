"""ALQG: phase-plane regions, coordinate descent on the weight boxes, smooth switching, SIL."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from acc_ecu.params import EcuParams
from acc_ecu.upper import FollowState
from acc_ecu.upper.alqg import RULES, AlqgController, Region, classify, descend
from acc_ecu.upper.lqr import lqr_gain
from conftest import follow_scenario, sil_summary
from hilbase.errors import UserError

TICK = 0.01
from acc_ecu.params import G_MPS2 as G
ALQG = dataclasses.replace(EcuParams(), controller="alqg")


@pytest.fixture(scope="module")
def ctrl() -> AlqgController:
    return AlqgController(ALQG, TICK, 1.5)


def box(region: Region) -> np.ndarray:
    """The region's box from the rule and the calibration: rows Q1, Q2, Q3, R as [lo, hi]."""
    a, w = ALQG.alqg, ALQG.lqr
    nominal = [w.q_d_err, w.q_v_rel, w.q_a_f, w.r]
    return np.array([[getattr(a, f"{lv.value}_lo") * n, getattr(a, f"{lv.value}_hi") * n]
                     for lv, n in zip(RULES[region], nominal)])


# Defaults: rows at |d_err| = 2 m, columns at |v_rel| = 1 m/s, dead zone |d_err| < 0.3 m inside #8.
# Ours d_err > 0 is too close (the report's distance error negative).
@pytest.mark.parametrize("d_err, v_rel, region", [
    (-5.0, 3.0, Region.R1), (-5.0, 0.0, Region.R2), (-5.0, -3.0, Region.R3),   # too far
    (1.0, 3.0, Region.R7), (1.0, 0.0, Region.R8), (1.0, -3.0, Region.R9),      # gap about right
    (5.0, 3.0, Region.R4), (5.0, 0.0, Region.R5), (5.0, -3.0, Region.R6),      # too close
    (0.1, 0.5, Region.DEAD_ZONE), (-0.29, -0.9, Region.DEAD_ZONE),
    (0.1, 3.0, Region.R7), (0.1, -3.0, Region.R9),  # the band outside #8 is not dead: the lead may be braking
    (2.0, 1.0, Region.R8), (2.01, 1.0, Region.R5), (2.0, 1.01, Region.R7),      # boundaries belong to the middle
    (0.3, 0.0, Region.R8), (-2.01, -1.01, Region.R3),
])
def test_phase_plane_regions(d_err, v_rel, region):
    assert classify(d_err, v_rel, ALQG.alqg) == region


def test_descent_lands_inside_the_box_meets_the_sum_constraint_and_lowers_j(ctrl):
    rng = np.random.default_rng(7)
    c_min = ALQG.alqg.sum_min_fraction * sum(ctrl.nominal)
    seen, moved, worst = set(), 0, 1.0
    for _ in range(2000):
        x = rng.normal(0.0, [4.0, 2.5, 0.8])
        region = classify(x[0], x[1], ALQG.alqg)
        table = ctrl.tables[region]
        warm = tuple(np.exp(rng.uniform(np.log(0.01), np.log(100.0), 4)) * ctrl.nominal)  # anywhere, any box
        start = table.start(warm)
        idx = descend(table, x, start, ALQG.alqg.max_sweeps)
        w, b = np.array(table.weights(idx)), box(region)
        assert np.all(w >= b[:, 0] * (1 - 1e-12)) and np.all(w <= b[:, 1] * (1 + 1e-12)), (region, w, b)
        assert w.sum() >= c_min
        assert sum(table.weights(start)) >= c_min  # the start is feasible too
        assert table.cost_at(idx, x) <= table.cost_at(start, x)
        seen.add(region)
        moved += idx != start
        feasible_j = np.where(table.feasible, table.cost @ np.array(
            [x[0] ** 2, x[1] ** 2, x[2] ** 2, x[0] * x[1], x[0] * x[2], x[1] * x[2]]), np.inf)
        worst = max(worst, table.cost_at(idx, x) / feasible_j.min())
    assert seen == set(Region)
    assert moved > 1000  # not vacuous: the descent does move off the warm start (measured 1961 of 2000)
    # Coordinate descent stops where no single weight can improve, which on the sum constraint need
    # not be the grid's best point (that needs two weights moved at once); it comes close:
    assert worst < 1.10  # measured 1.027 (median 1.0015; at the grid optimum in 15 % of the states)


def test_rules_make_safe_regions_gentle_and_closing_ones_quick(ctrl):
    """The gains the descent chooses, against the nominal (lqr) gain [report rules 1-5]."""
    rng = np.random.default_rng(3)
    k: dict[Region, list[np.ndarray]] = {r: [] for r in Region}
    for sigma in ([4.0, 2.5, 0.8], [0.3, 0.8, 0.3]):  # wide, and near the origin for #8 and the dead zone
        for _ in range(1000):
            x = rng.normal(0.0, sigma)
            region = classify(x[0], x[1], ALQG.alqg)
            table = ctrl.tables[region]
            k[region].append(table.gains[descend(table, x, table.start(ctrl.nominal), 3)])
    ks = {r: np.array(v) for r, v in k.items()}
    assert min(len(v) for v in ks.values()) > 50
    nominal = lqr_gain(ALQG, TICK, 1.5)  # [0.351, -0.833, 0.532]
    safe = np.concatenate([ks[r] for r in (Region.R1, Region.R2, Region.R3, Region.R4, Region.R5, Region.R7)])
    for gentle in (safe, ks[Region.DEAD_ZONE]):  # rules 2, 3, 5: smaller weight on d_err and v_rel
        assert gentle[:, 0].max() < nominal[0] and -gentle[:, 1].max() < -nominal[1]  # measured 0.27, 0.72
    for closing in (ks[Region.R9], ks[Region.R6]):  # rule 4: small Q3, less damping of the own acceleration
        assert np.median(closing[:, 2]) < 0.95 * nominal[2]  # measured 0.49
        assert np.median(closing[:, 0]) > 1.2 * np.median(safe[:, 0])  # measured 0.31 vs 0.24
    assert np.median(ks[Region.R8][:, 2]) > nominal[2]  # rule 1: large Q3 in the steady state; measured 0.60


def _drive(controller: AlqgController, seconds: float = 30.0):
    """A synthetic, kinematically consistent state sweep (d_err' = -v_rel) across the rows,
    columns and dead zone; returns the output and the region every tick."""
    t = np.arange(0.0, seconds, TICK)
    w = 2 * np.pi / 10.0
    v_rel = 2.0 * np.sin(w * t)
    d_err = 3.2 * np.cos(w * t) + 0.6 * np.sin(0.37 * t)
    v_rel = v_rel - 0.6 * 0.37 * np.cos(0.37 * t)
    s, u_prev, us, regions = controller.initial_state(), 0.0, [], []
    for d, v in zip(d_err, v_rel):
        u_prev, s = controller.step(FollowState(d, v, 0.0, 20.0, 35.0 - d, u_prev), s)
        us.append(u_prev)
        regions.append(classify(s.kf.x[0], s.kf.x[1], controller.p))
    return np.array(us), np.array(regions)


def test_no_acceleration_step_when_the_region_changes(ctrl):
    u, regions = _drive(ctrl)
    changes = np.flatnonzero(np.diff(regions) != 0)
    assert len(set(regions.tolist())) >= 7 and len(changes) >= 20
    assert np.max(np.abs(np.diff(u))) < 0.03  # m/s^2 per 10 ms tick (measured 0.018)
    # The same sweep with the gain switched almost at once steps u where the region changes.
    fast = dataclasses.replace(ALQG, alqg=dataclasses.replace(ALQG.alqg, switch_time_constant_s=0.01))
    u_fast, r_fast = _drive(AlqgController(fast, TICK, 1.5))
    du = np.abs(np.diff(u_fast))
    at_change = np.diff(r_fast) != 0
    assert du[at_change].max() > 3 * 0.03  # measured 0.30 (and 0.11 where the descent moves within a region)


def test_calibrations_the_method_cannot_use_are_refused():
    bad_sum = dataclasses.replace(ALQG, alqg=dataclasses.replace(ALQG.alqg, nominal_hi=0.8, sum_min_fraction=1.0))
    with pytest.raises(UserError, match="sum_min_fraction"):
        AlqgController(bad_sum, TICK, 1.5)
    with pytest.raises(UserError, match="positive"):
        AlqgController(dataclasses.replace(ALQG, lqr=dataclasses.replace(ALQG.lqr, q_a_f=0.0)), TICK, 1.5)


def test_sil_settles_to_the_desired_gap(network, tmp_path):
    # 12.5 m farther back than d_des = 27.5 m, the lead at a steady 15 m/s: region #2 -> #8 -> dead zone.
    s, data = sil_summary(network, follow_scenario(tmp_path, gap=40.0), params=ALQG)
    t, gap, v = data.truth["t_s"], data.truth["gap_m"], data.truth["ego_speed_mps"]
    late = t > 30.0
    assert np.max(np.abs(gap[late] - (1.5 * v[late] + 5.0))) < 0.3  # measured 0.015
    assert np.max(np.abs(v[late] - 15.0)) < 0.05  # measured 0.005
    assert s["max_accel_mps2"] < 2.3  # rule 3, gentler on a far target: measured 2.01 (lqr 2.46, the 0.25 g clip)
    assert not s["collision"] and s["actuator_overlap_ticks"] == 0


def test_sil_bounded_distance_error_after_a_lead_speed_step(network, tmp_path):
    # Lead 15 -> 10 m/s within 2 s, with sensor noise.
    s, data = sil_summary(network, follow_scenario(tmp_path, gap=27.5, lead_end=10.0, noise="true"), params=ALQG)
    t, gap, v = data.truth["t_s"], data.truth["gap_m"], data.truth["ego_speed_mps"]
    err = gap - (1.5 * v + 5.0)
    assert np.max(np.abs(err)) < 2.0  # measured 0.87 (lqr 0.68)
    assert np.max(np.abs(err[t > 30.0])) < 0.3  # measured 0.03
    assert s["min_accel_mps2"] >= -0.25 * G - 0.3
    assert s["mode_switches"] == 0


@pytest.mark.parametrize("name", ["lead-sinusoidal-ideal", "lead-sinusoidal-noisy"])
def test_sil_follows_the_sinusoidal_lead(network, name):
    s, _ = sil_summary(network, name, params=ALQG)
    assert not s["collision"] and s["mode_switches"] == 0
    assert s["rms_distance_error_m"] < 1.2  # measured 0.59 both (lqr 0.36)
    assert s["rms_rel_speed_mps"] < 1.5  # measured 1.01 (lqr 0.95)
    assert max(s["max_accel_mps2"], -s["min_accel_mps2"]) < 0.15 * G  # measured 0.091 g, 0.094 g noisy
    assert s["actuator_overlap_ticks"] == 0


def test_sil_lead_brakes_to_stop(network):
    s, data = sil_summary(network, "lead-brakes-to-stop-40kph", params=ALQG)
    assert not s["collision"] and s["min_gap_m"] > 3.0  # measured 4.33 (lqr 4.47)
    assert s["final_speed_mps"] < 0.05
    assert 3.0 < data.truth["gap_m"][-1] < 7.0
    assert s["min_accel_mps2"] >= -0.25 * G - 0.3


def test_weight_boxes_out_of_order_are_refused(tmp_path):
    from hilbase import params as hparams
    from hilbase.errors import UserError
    p = tmp_path / "cal.toml"
    p.write_text("[alqg]\nnominal_lo = 0.4\n")  # below lower_hi = 0.5: a 'lower' rule could land on nominal
    with pytest.raises(UserError, match=r"alqg\.lower_hi"):
        hparams.load(EcuParams, p)
