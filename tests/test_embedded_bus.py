"""The embedded bus: its model of a CAN bus (bit timing, arbitration, queues) and the real server and plugin."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import flood
from embedded_bus.model import BusModel, frame_bits, trace_load

BIT_S = 1 / 500_000
FRAME_S = 135 * BIT_S  # an 8-byte standard frame, worst-case stuffing


def test_frame_lengths_are_the_worst_case_of_can_schedulability_analysis():
    assert frame_bits(8) == 135 and frame_bits(0) == 55 and frame_bits(8, extended=True) == 160


def test_an_idle_bus_hands_a_frame_over_at_once_and_is_busy_for_its_length():
    bus = BusModel()
    bus.offer(1.0, 0x100, 8, "a", "n1")
    bus.offer(1.0, 0x200, 8, "b", "n2")
    d = bus.advance(1.0)
    assert [(x.frame, x.start_s) for x in d] == [("a", 1.0)]
    d = bus.advance(1.0 + FRAME_S)
    assert [(x.frame, x.start_s) for x in d] == [("b", pytest.approx(1.0 + FRAME_S))]


def test_frames_offered_at_the_same_instant_contend_by_id_whatever_the_order_of_offering():
    bus = BusModel()
    for frame_id in (0x302, 0x300, 0x301, 0x100):
        bus.offer(2.0, frame_id, 8, frame_id, f"n{frame_id}")
    assert [d.frame for d in bus.advance(3.0)] == [0x100, 0x300, 0x301, 0x302]


def test_the_lowest_id_wins_whenever_the_bus_falls_idle():
    bus = BusModel()
    bus.offer(0.0, 0x300, 8, "first-but-low", "ecu")
    bus.offer(0.00001, 0x100, 8, "hi", "sim")
    bus.offer(0.00002, 0x200, 8, "mid", "sim")
    order = [d.frame for d in bus.advance(1.0)]
    assert order == ["first-but-low", "hi", "mid"]  # the first was alone on an idle bus; then by id


@settings(max_examples=100, deadline=None)
@given(ids=st.lists(st.integers(0, 0x7FF), min_size=2, max_size=40))
def test_frames_pending_together_leave_in_id_order_and_never_overlap(ids):
    bus = BusModel(queue_depth=1000)
    bus.offer(0.0, 0x7FF, 8, (-1, 0x7FF), "blocker")  # holds the bus while the rest queue up
    for k, i in enumerate(ids):
        bus.offer(1e-6 * (k + 1), i, 8, (k, i), f"n{k}")
    d = bus.advance(10.0)
    got = [x.frame[1] for x in d[1:]]
    assert got == sorted(ids)
    starts = [x.start_s for x in d]
    assert all(b - a >= FRAME_S - 1e-12 for a, b in zip(starts, starts[1:]))


def test_a_full_transmit_queue_drops_and_a_babbler_leaves_no_backlog():
    bus = BusModel(queue_depth=8)
    for k in range(10_000):  # 10,000 frames/s on id 1 for a second: 2.7 times what 500 kbit/s carries
        bus.offer(k * 1e-4, 0x001, 8, "babble", "babbler")
        if k == 5000:
            bus.offer(0.5, 0x100, 8, "starved", "sim")
    out = bus.advance(1.0)
    assert "starved" not in [d.frame for d in out]       # starved while it babbles
    assert bus.dropped["babbler"] > 6000
    bus.offer(1.0, 0x100, 8, "after", "sim")
    rest = bus.advance(1.1)
    last = max(d.start_s for d in rest)
    assert last < 1.0 + 10 * FRAME_S                     # at most its queue (8) left, then ours
    assert [d.frame for d in rest][-2:] == ["starved", "after"]
    assert bus.summary()["load_max_window"] > 0.99


def test_bus_load_from_a_trace_matches_the_model():
    msgs = [can.Message(timestamp=k * 0.001, arbitration_id=0x100, data=bytes(8), is_extended_id=False)
            for k in range(1000)]
    assert trace_load(msgs)["load_mean"] == pytest.approx(1000 * FRAME_S / 1.0, rel=0.01)


@pytest.fixture
def server(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "embedded_bus", "--stats-out", str(tmp_path / "bus.json")],
                            stdout=subprocess.PIPE, text=True)
    channel = proc.stdout.readline().strip()
    yield channel, tmp_path / "bus.json"
    proc.send_signal(signal.SIGTERM)
    proc.wait(10)


def test_the_server_binds_loopback_and_python_can_opens_it_by_interface_name(server):
    channel, _ = server
    assert channel.startswith("127.0.0.1:")
    assert "embedded" in can.VALID_INTERFACES  # the can.interface entry point
    with can.Bus(interface="embedded", channel=channel) as a, can.Bus(interface="embedded", channel=channel) as b:
        a.send(can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False))
        got = b.recv(5.0)
        assert got is not None and got.arbitration_id == 0x123 and bytes(got.data) == b"\x01\x02"
        assert a.recv(0.2) is None  # no echo of one's own frames
        assert abs(got.timestamp - time.time()) < 1.0  # stamped when it won the bus, in epoch seconds
        assert b.stats.frames_rx == 1 and b.stats.relay.n == 1


def test_a_client_asking_for_another_bitrate_is_refused(server):
    channel, _ = server
    with pytest.raises(can.CanInitializationError, match="500000 bit/s, not 250000"):
        can.Bus(interface="embedded", channel=channel, bitrate=250000)


def test_python_cans_own_logger_attaches_by_name(server, tmp_path):
    channel, _ = server
    log = tmp_path / "x.log"
    logger = subprocess.Popen([sys.executable, "-m", "can.logger", "-i", "embedded", "-c", channel, "-f", str(log)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    with can.Bus(interface="embedded", channel=channel) as a:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not (log.exists() and log.stat().st_size):
            a.send(can.Message(arbitration_id=0x42, data=b"\xaa", is_extended_id=False))
            time.sleep(0.05)
    logger.send_signal(signal.SIGINT)
    logger.wait(20)
    with can.LogReader(str(log)) as reader:
        assert any(m.arbitration_id == 0x42 for m in reader)


def test_a_flooding_node_is_throttled_and_counted_and_the_bus_carries_no_more_than_its_bitrate(server):
    channel, stats_path = server
    received = []
    with can.Bus(interface="embedded", channel=channel) as flooder, \
            can.Bus(interface="embedded", channel=channel) as rx:
        stop = threading.Event()

        def listen():
            while not stop.is_set():
                m = rx.recv(0.1)
                if m is not None:
                    received.append(m.timestamp)
        th = threading.Thread(target=listen)
        th.start()
        t0, t_end, sent = flood(flooder, 1.0)
        time.sleep(0.5)
        stop.set()
        th.join()
    span = [t for t in received if t0 <= t <= t_end + 0.05]
    assert len(span) <= 1.05 * (t_end - t0 + 0.05) / FRAME_S  # never beyond the bitrate
    assert len(received) < sent                               # the rest was dropped at the flooder's queue
    late = [t for t in received if t > t_end + 0.1]
    assert not late                                           # no backlog outlives the flood
