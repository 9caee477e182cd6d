"""The E2E receive side (dbc.e2e) on real encoded frames: sequence check, degradation, timeouts, latches."""

from __future__ import annotations

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbc import Network
from dbc.e2e import Check, InputMonitor, Reason, SupervisionParams, Validity

NET = Network.load()
CYCLE = NET.cycle_time_s("VEHICLE_STATE")  # 10 ms


def frames(n: int, name: str = "VEHICLE_STATE", speed: float = 10.0) -> list[can.Message]:
    tx = NET.transmitter()
    return [tx.encode(name, {"EgoSpeed": speed}) for _ in range(n)]


def monitor(**kw) -> InputMonitor:
    return InputMonitor("VEHICLE_STATE", CYCLE, SupervisionParams(**kw))


def feed(m: InputMonitor, msgs, t0: float = 0.0, dt: float = CYCLE) -> list[Check]:
    return [m.on_frame(NET.decode(f), t0 + k * dt) for k, f in enumerate(msgs)]


def test_a_regular_sender_is_valid_through_the_counter_wrap():
    m = monitor()
    assert feed(m, frames(40)) == [Check.OK] * 40
    assert m.evaluate(39 * CYCLE) == (Validity.VALID, Reason.NONE)


def test_a_lost_frame_is_explained_by_the_time_it_left_open():
    m = monitor()
    f = frames(6)
    feed(m, f[:3])
    assert m.on_frame(NET.decode(f[4]), 4 * CYCLE) is Check.OK_SOME_LOST
    assert m.on_frame(NET.decode(f[5]), 5 * CYCLE) is Check.OK


def test_silence_degrades_after_late_cycles_and_is_a_timeout_after_timeout_cycles():
    m = monitor(late_cycles=1.5, timeout_cycles=3.0, min_timeout_s=0.0)
    f = frames(20)
    feed(m, f[:5])                                   # last good frame at 40 ms
    assert m.evaluate(0.05)[0] is Validity.VALID     # 10 ms old
    assert m.evaluate(0.056) == (Validity.DEGRADED, Reason.LATE)
    assert m.evaluate(0.070) == (Validity.DEGRADED, Reason.LATE)   # 30 ms: not yet beyond
    assert m.evaluate(0.0701) == (Validity.INVALID, Reason.TIMEOUT)
    # The sender comes back after 10 lost frames: the counter jump is what 11 cycles explain.
    assert m.on_frame(NET.decode(f[15]), 0.15) is Check.OK_SOME_LOST
    assert m.evaluate(0.15) == (Validity.VALID, Reason.NONE)
    assert [(t.validity, t.reason) for t in m.transitions] == [
        (Validity.VALID, Reason.NONE), (Validity.DEGRADED, Reason.LATE), (Validity.INVALID, Reason.TIMEOUT),
        (Validity.VALID, Reason.NONE)]


def test_a_fast_input_is_never_lost_sooner_than_the_minimum_timeout():
    """Three cycles of a 10 ms frame would be 30 ms: less than a bench PC may hold a process up."""
    m = monitor()  # defaults: 3 cycles, at least 100 ms
    feed(m, frames(3))
    assert m.evaluate(0.02 + 0.0999)[0] is Validity.DEGRADED
    assert m.evaluate(0.02 + 0.1001) == (Validity.INVALID, Reason.TIMEOUT)
    slow = InputMonitor("RADAR_OBJ_1", 0.05, SupervisionParams())
    slow.on_frame(NET.decode(NET.transmitter().encode("RADAR_OBJ_1", {"Range": 30.0})), 0.0)
    assert slow.evaluate(0.1499)[0] is Validity.DEGRADED and slow.evaluate(0.1501)[0] is Validity.INVALID


def test_a_jump_time_does_not_explain_is_a_wrong_sequence_and_data_waits_for_resync():
    m = monitor(sync_frames=2)
    f = frames(12, speed=10.0)
    feed(m, f[:3])
    jumped = frames(20, speed=33.0)[8:]  # another sequence (counter 8..) one cycle later
    checks = feed(m, jumped[:4], t0=3 * CYCLE)
    assert checks == [Check.WRONG_SEQUENCE, Check.SYNC, Check.SYNC, Check.OK]
    assert m.value["EgoSpeed"] == 33.0  # used only from the frame after the resync


def test_a_frozen_sender_repeats_and_is_invalid_once_the_window_holds_too_many():
    m = monitor(max_window_errors=2)
    f = frames(5)
    feed(m, f)
    checks = feed(m, [f[-1]] * 3, t0=5 * CYCLE)
    assert checks == [Check.REPEATED] * 3
    assert m.evaluate(7 * CYCLE) == (Validity.INVALID, Reason.REPEATED)


def test_a_single_bad_crc_degrades_three_in_the_window_are_invalid():
    m = monitor(max_window_errors=2)
    f = frames(10)
    feed(m, f[:4])
    bad = [can.Message(arbitration_id=x.arbitration_id, data=bytes([x.data[0] ^ 1]) + bytes(x.data[1:]),
                       is_extended_id=False) for x in f[4:7]]
    assert m.on_frame(NET.decode(bad[0]), 4 * CYCLE) is Check.CRC_ERROR
    assert m.evaluate(4 * CYCLE) == (Validity.DEGRADED, Reason.CRC)
    assert m.on_frame(NET.decode(f[5]), 5 * CYCLE) is Check.OK_SOME_LOST  # frame 4's counter never arrived
    assert m.evaluate(5 * CYCLE)[0] is Validity.VALID
    feed(m, bad[1:] + bad[:1], t0=6 * CYCLE)
    assert m.evaluate(8 * CYCLE) == (Validity.INVALID, Reason.CRC)


def test_a_replayed_frame_beside_the_live_sender_is_invalid_within_a_few_cycles_and_until_it_stops():
    """The issue's probe: one captured frame replayed at the sender's rate, interleaved with the live one."""
    m = monitor()
    live = frames(80, speed=20.0)
    replay = frames(5, speed=3.0)[4]
    t = 0.0
    invalid_from = None
    for k, f in enumerate(live):
        m.on_frame(NET.decode(f), t)
        if 10 <= k < 50:
            m.on_frame(NET.decode(replay), t + 0.004)
        if k >= 10 and invalid_from is None and m.evaluate(t + 0.005)[0] is Validity.INVALID:
            invalid_from = k
        if 10 <= k < 50:
            assert m.value["EgoSpeed"] == 20.0  # the replayed speed is never used
        t += CYCLE
        if k == 49:
            assert m.evaluate(t)[0] is Validity.INVALID and m.reason in (Reason.SEQUENCE, Reason.REPEATED)
    assert invalid_from is not None and invalid_from - 10 <= 3
    assert m.evaluate(t)[0] is Validity.VALID  # the window is clean again 30 frames after the replay stopped


def test_values_out_of_range_are_never_used():
    m = monitor()
    f = frames(3)
    feed(m, f[:2])
    out = bytearray(f[2].data)
    out[2:4] = (0xFFFF).to_bytes(2, "little")  # EgoSpeed 655.35 m/s, beyond its [0, 100]
    out[0] = NET.crc(bytes(out[1:]), "VEHICLE_STATE")
    msg = can.Message(arbitration_id=f[2].arbitration_id, data=out, is_extended_id=False)
    assert m.on_frame(NET.decode(msg), 2 * CYCLE) is Check.OUT_OF_RANGE
    assert m.value["EgoSpeed"] == 10.0
    assert m.evaluate(2 * CYCLE) == (Validity.DEGRADED, Reason.RANGE)


def test_parameters_are_checked():
    from hilbase.errors import UserError
    with pytest.raises(UserError, match="timeout_cycles"):
        SupervisionParams(late_cycles=3.0, timeout_cycles=2.0).check()
    with pytest.raises(UserError, match="max_window_errors"):
        SupervisionParams(window_frames=4, max_window_errors=4).check()


@settings(max_examples=150, deadline=None)
@given(gaps=st.lists(st.integers(1, 3), min_size=5, max_size=120),
       jitter=st.lists(st.floats(-0.4, 0.4), min_size=120, max_size=120))
def test_one_consistent_sender_with_losses_and_jitter_never_looks_like_a_second_one(gaps, jitter):
    """No false alarms: a sender that loses up to two frames at a time, arriving within +/- 0.4 cycle of its
    slot, never produces a repeat or a wrong sequence."""
    m = monitor()
    f = frames(sum(gaps) + 1)
    k = 0
    for j, gap in enumerate(gaps):
        k += gap
        check = m.on_frame(NET.decode(f[k]), (k + jitter[j]) * CYCLE)
        assert check in (Check.OK, Check.OK_SOME_LOST), (j, gap)


@settings(max_examples=100, deadline=None)
@given(offset=st.floats(0.05, 0.95), start=st.integers(0, 15), rate=st.sampled_from([1, 2]))
def test_a_second_sender_beside_the_live_one_is_always_found(offset, start, rate):
    """Whatever its phase, counter and rate (same or twice the live one), an independent sender on the id
    makes the input invalid within 8 live cycles."""
    m = monitor()
    live = frames(40, speed=20.0)
    other = frames(start + 80, speed=5.0)[start:]
    j = 0
    for k, f in enumerate(live):
        m.on_frame(NET.decode(f), k * CYCLE)
        for r in range(rate):
            m.on_frame(NET.decode(other[j]), (k + offset * (r + 1) / rate) * CYCLE)
            j += 1
        if k >= 8:
            assert m.evaluate((k + 0.99) * CYCLE)[0] is Validity.INVALID, k
