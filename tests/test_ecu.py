"""The ECU on its own: calibration loading, the LQR design, input supervision through real frames."""

from __future__ import annotations

import numpy as np
import pytest

from acc_ecu.node import EcuNode
from acc_ecu.params import EcuParams
from acc_ecu.signals import FaultReason, FaultSource, Mode
from acc_ecu.upper.lqr import lqr_gain
from acc_ecu.upper.model import discrete
from dbc.e2e import Check
from hilbase import params as hparams
from hilbase.errors import UserError

TICK = 0.01


def test_params_load_override_and_refuse(tmp_path):
    p = tmp_path / "cal.toml"
    p.write_text("[spacing]\nd0_m = 7.0\n[lqr]\nr = 3.0\n")
    cal = hparams.load(EcuParams, p)
    assert cal.spacing.d0_m == 7.0 and cal.lqr.r == 3.0 and cal.lqr.q_d_err == EcuParams().lqr.q_d_err
    for body, key in [("[spacing]\nd0_m = -1.0\n", "spacing.d0_m"), ("[lqr]\nrr = 1.0\n", "lqr.rr"),
                      ('controller = "fuzzy"\n', "controller"), ("[limits]\na_max_mps2 = 'x'\n", "limits.a_max_mps2")]:
        p.write_text(body)
        with pytest.raises(UserError, match=key.replace(".", r"\.")):
            hparams.load(EcuParams, p)


def test_lqr_gain_stabilises_the_zoh_model_with_the_right_signs():
    params = EcuParams()
    for gap in (0.8, 1.5, 3.0):
        k = lqr_gain(params, TICK, gap)
        sys = discrete(gap, params.plant, TICK)
        closed = sys.A - sys.B[:, :1] @ k[None, :]
        assert np.max(np.abs(np.linalg.eigvals(closed))) < 1.0
        # Too close (d_err > 0) -> brake; lead faster (v_rel > 0) -> accelerate.
        assert k[0] > 0.0 and k[1] < 0.0


def test_lqr_regulates_the_model_from_an_offset():
    params = EcuParams()
    sys = discrete(1.5, params.plant, TICK)
    k = lqr_gain(params, TICK, 1.5)
    x = np.array([5.0, -2.0, 0.0])
    peak = 0.0
    for _ in range(3000):
        u = float(np.clip(-k @ x, params.limits.a_min_mps2, params.limits.a_max_mps2))
        peak = max(peak, abs(u))
        x = sys.A @ x + sys.B[:, 0] * u
    assert np.all(np.abs(x) < 0.05)
    assert peak <= 0.25 * 9.80665 + 1e-9


def _sensor_frames(network, tx, speed=15.0, gap=30.0, valid_radar=True):
    """One of every input frame with consistent content."""
    tx_by = {n: tx[network.message(n).senders[0]] for n in network.names if network.message(n).senders[0] in tx}
    frames = [tx_by["VEHICLE_STATE"].encode("VEHICLE_STATE", {"EgoSpeed": speed}),
              tx_by["WHEEL_SPEEDS"].encode("WHEEL_SPEEDS", dict.fromkeys(
                  ("WheelSpeedFL", "WheelSpeedFR", "WheelSpeedRL", "WheelSpeedRR"), speed)),
              tx_by["DRIVER_INPUTS"].encode("DRIVER_INPUTS", {"MainSwitch": 1, "SetButton": 1,
                                                             "SetSpeedRequest": 25.0, "TimeGapSetting": 1.5})]
    for k in range(1, 5):
        sig = {"Valid": 1, "Range": gap, "RangeRate": 0.0, "ObjectID": 1} if (k == 1 and valid_radar) else {}
        frames.append(tx_by[f"RADAR_OBJ_{k}"].encode(f"RADAR_OBJ_{k}", sig))
    for k in (1, 2):
        frames.append(tx_by[f"CAMERA_OBJ_{k}"].encode(f"CAMERA_OBJ_{k}", {}))
    return frames


@pytest.fixture
def ecu_and_tx(network):
    tx = {n: network.transmitter(n) for n in ("CHASSIS", "HMI", "RADAR", "CAMERA")}
    return EcuNode(network, EcuParams(), TICK), tx


def _status(network, frames):
    return [network.decode(f).signals for f in frames if network.name_of(f.arbitration_id) == "ACC_STATUS"][-1]


def test_missing_inputs_fault_and_fresh_inputs_engage(network, ecu_and_tx):
    ecu, tx = ecu_and_tx
    out = ecu.tick(0.0)
    st = _status(network, out)
    assert st["Mode"] == Mode.FAULT and st["FaultReason"] == FaultReason.INPUT_MISSING
    for f in _sensor_frames(network, tx):
        ecu.receive(f, 0.005)
    ecu.tick(0.01)
    assert ecu.last_outputs.mode == Mode.FOLLOW and ecu.last_outputs.target_detected
    assert ecu.last_outputs.fault == FaultReason.NONE


def test_stale_radar_faults_with_zero_throttle_and_its_source(network, ecu_and_tx):
    ecu, tx = ecu_and_tx
    t = 0.0
    radar_period = network.cycle_time_s("RADAR_OBJ_1")
    # Everything fresh until t = 0.1 s; then the radar falls silent while the rest keeps coming.
    while t < 1.0:
        for f in _sensor_frames(network, tx):
            name = network.name_of(f.arbitration_id)
            if not (name.startswith("RADAR") and t > 0.1):
                ecu.receive(f, t)
        ecu.tick(t)
        o = ecu.last_outputs
        if t < 0.1 + 3 * radar_period - 1e-9:
            assert o.fault == FaultReason.NONE, t
        elif t > 0.1 + 3 * radar_period + TICK:
            assert (o.mode, o.fault, o.fault_source) == (Mode.FAULT, FaultReason.INPUT_STALE, FaultSource.RADAR), t
            assert not o.throttle_active and o.throttle_v <= EcuParams().vehicle_model.throttle_v_closed
        t = round(t + TICK, 6)


def test_frames_failing_their_crc_are_not_used(network, ecu_and_tx):
    ecu, tx = ecu_and_tx
    frames = _sensor_frames(network, tx, gap=30.0)
    for f in frames:
        ecu.receive(f, 0.0)
    ecu.tick(0.0)
    assert ecu.inputs(0.0).radar[0].range_m == pytest.approx(30.0)
    bad = _sensor_frames(network, tx, gap=12.0)[3]  # RADAR_OBJ_1 saying 12 m ...
    bad.data[3] ^= 0x01                              # ... corrupted on the wire
    ecu.receive(bad, 0.02)
    assert ecu.inputs(0.02).radar[0].range_m == pytest.approx(30.0)
    assert ecu.monitors["RADAR_OBJ_1"].counts[Check.CRC_ERROR] == 1
    # If the corrupted frames keep coming, the input is invalid and the fault names the CRC.
    t = 0.02
    while t < 0.3:
        for f in _sensor_frames(network, tx):
            if network.name_of(f.arbitration_id) == "RADAR_OBJ_1":
                f.data[3] ^= 0x01
            ecu.receive(f, t)
        t = round(t + TICK, 6)
    o_inputs = ecu.inputs(t)
    assert (o_inputs.fault, o_inputs.fault_source) == (FaultReason.E2E_CRC, FaultSource.RADAR)


def test_set_pressed_during_start_up_engages_once_inputs_are_complete(network, ecu_and_tx):
    ecu, tx = ecu_and_tx
    frames = _sensor_frames(network, tx)
    driver = [f for f in frames if network.name_of(f.arbitration_id) == "DRIVER_INPUTS"]
    ecu.receive(driver[0], 0.0)  # Set already held, the other inputs not there yet
    ecu.tick(0.0)
    assert ecu.last_outputs.mode == Mode.FAULT
    for f in _sensor_frames(network, tx):
        ecu.receive(f, 0.01)
    ecu.tick(0.01)
    assert ecu.last_outputs.mode == Mode.FOLLOW


def test_params_print_as_toml_that_loads_back(tmp_path):
    p = tmp_path / "all.toml"
    p.write_text(hparams.to_toml(EcuParams()))
    assert hparams.load(EcuParams, p) == EcuParams()


def test_a_frozen_sender_repeating_its_counter_is_a_fault(network, ecu_and_tx):
    ecu, tx = ecu_and_tx
    t = 0.0
    frozen = None
    while t < 0.5:
        for f in _sensor_frames(network, tx):
            if network.name_of(f.arbitration_id) == "RADAR_OBJ_1" and t > 0.1:
                frozen = frozen or f  # the same frame, counter and all, again and again
                f = frozen
            ecu.receive(f, t)
        ecu.tick(t)
        t = round(t + TICK, 6)
    assert ecu.monitors["RADAR_OBJ_1"].counts[Check.REPEATED] > 30
    o = ecu.last_outputs
    assert (o.mode, o.fault, o.fault_source) == (Mode.FAULT, FaultReason.E2E_REPEATED, FaultSource.RADAR)
    assert o.take_over_request  # it was engaged when the fault hit


def test_target_selection_keeps_cars_in_the_next_lane_out():
    from acc_ecu.params import PerceptionParams
    from acc_ecu.perception.target import select_target
    from acc_ecu.signals import CameraObject, RadarObject
    p = PerceptionParams()
    lead = RadarObject(30.0, 0.0, 0.2, 1)
    beside = RadarObject(27.0, 0.0, 3.5, 2)          # next lane, nearer
    cam = (CameraObject(30.5, 0.0, 1, 90.0, 1), CameraObject(27.2, 0.0, 2, 90.0, 2))
    assert select_target((lead, beside), cam, p).object_id == 1
    cutting_in = RadarObject(20.0, -1.0, 2.3, 3)     # just outside the lane, camera already says ego lane
    cam_in = cam + (CameraObject(20.3, -1.0, 1, 90.0, 3),)
    assert select_target((lead, beside, cutting_in), cam_in, p).object_id == 3
    assert select_target((lead, beside, cutting_in), cam, p).object_id == 1
    # Radar dropout: the camera alone, only when it is confident.
    assert select_target((), (CameraObject(25.0, 0.0, 1, 90.0, 4),), p).gap_m == 25.0
    assert select_target((), (CameraObject(25.0, 0.0, 1, 20.0, 4),), p) is None


def test_designs_per_time_gap_level_lazily_in_sil_and_all_up_front_in_real_time():
    from acc_ecu.designs import Designs
    params = EcuParams()
    sil = Designs(params, TICK)
    assert len(sil._ready) == 1  # just the default level
    level, ctrl = sil.get(2.1)  # the nearest design level: 2.0 s
    assert level * params.spacing.design_time_gap_step_s == pytest.approx(2.0)
    assert np.allclose(ctrl.k, lqr_gain(params, TICK, 2.0))
    assert sil.get(1.9)[1] is ctrl and sil.get(1.5)[1] is not ctrl
    assert sil.get(0.3)[0] == sil.get(0.8)[0]  # out of range: clamped to the accepted range
    rt = Designs(params, TICK, all_up_front=True)
    assert len(rt._ready) == 5  # 1.0, 1.5, 2.0, 2.5, 3.0 s: nothing left to design inside a tick
