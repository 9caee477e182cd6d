"""The monitor's receive side: every frame decoded and E2E-checked, into a small state the view draws from.

A :class:`Receiver` thread reads the bus and does nothing else: decode with the
DBC (:meth:`dbc.Network.decode`: CRC and ranges), judge the sequence with the
receive side both boxes use (:class:`dbc.e2e.InputMonitor`, one per message),
and update counters, the latest usable values and short trend rings, under one
lock. The view takes a :meth:`BusState.snapshot` a few times a second; drawing
never holds up reading, so the monitor keeps up with the bus.

Time is the frames' own timestamps (when each won the bus), never the
monitor's clock: a monitor held up for a moment finds its frames later, but
their sequence is judged on when they were sent, so its own lateness is no E2E
error, and a counter gap it still finds means frames it did not get.
"""

from __future__ import annotations

import collections
import threading
from dataclasses import dataclass

import can

from acc_ecu.params import PerceptionParams
from acc_ecu.perception.target import select_target
from acc_ecu.node import camera_object, radar_object
from dbc import Network
from dbc.e2e import Check, InputMonitor

TREND_S = 20.0  # what a trend line spans
TARGET_GAP = "target gap"  # the trend key of the gap computed from the radar and camera objects
COUNTER_CHECKS = (Check.REPEATED, Check.OLD, Check.WRONG_SEQUENCE)
RADAR_SIGNALS = frozenset({"Range", "RangeRate", "LateralOffset", "ObjectID", "Valid"})
CAMERA_SIGNALS = frozenset({"Distance", "RelSpeed", "Lane", "Confidence", "ObjectID", "Valid"})


@dataclass
class MessageCounts:
    """What arrived of one DBC message: frames, the E2E verdicts, the first and last frame time."""

    frame_id: int
    monitor: InputMonitor
    frames: int = 0
    first_t: float | None = None
    last_t: float | None = None

    def figures(self) -> dict:
        c = self.monitor.counts
        return {"id": self.frame_id, "frames": self.frames, "first_t": self.first_t, "last_t": self.last_t,
                "crc_errors": c[Check.CRC_ERROR], "counter_errors": sum(c[k] for k in COUNTER_CHECKS),
                "range_errors": c[Check.OUT_OF_RANGE], "gaps": c[Check.OK_SOME_LOST],
                "checks": self.monitor.checks_json()}


@dataclass(frozen=True)
class Snapshot:
    """A consistent copy of the state for one drawing: no reference into what the receiver mutates."""

    messages: dict[str, dict]           # name -> MessageCounts.figures()
    values: dict[str, dict[str, float]]  # name -> signals of its last usable frame
    trends: dict[str, list[tuple[float, float | None]]]  # "MSG.Signal" or TARGET_GAP -> (t, value)
    target_gap_m: float | None
    unknown: dict[str, int]              # frames the DBC does not define, by id
    t_first: float | None
    t_last: float | None
    error: str | None

    @property
    def e2e_errors(self) -> int:
        """Frames that failed an E2E check (CRC, counter or range), all messages."""
        return sum(m["crc_errors"] + m["counter_errors"] + m["range_errors"] for m in self.messages.values())


class BusState:
    """Counters, latest values and trends of everything the network defines, fed one frame at a time."""

    def __init__(self, network: Network, trend_keys: list[str]):
        self.network = network
        self._lock = threading.Lock()
        self._messages = {n: MessageCounts(network.frame_id(n), InputMonitor(n, network.cycle_time_s(n)))
                          for n in network.names}
        self._radar = _objects(network, "RADAR_OBJ_", RADAR_SIGNALS)
        self._camera = _objects(network, "CAMERA_OBJ_", CAMERA_SIGNALS)
        self._objects = frozenset(self._radar + self._camera)
        self._trends: dict[str, collections.deque] = {}
        self._trended: dict[str, list[tuple[str, collections.deque]]] = collections.defaultdict(list)
        for key in trend_keys:
            name, _, signal = key.partition(".")
            feeds = [name] if signal else self._objects
            # every sample of the span, with room for jitter; the view cuts the span by time
            depth = int(1.5 * TREND_S * sum(1 / network.cycle_time_s(n) for n in feeds)) + 1
            self._trends[key] = ring = collections.deque(maxlen=depth)
            if signal:
                self._trended[name].append((signal, ring))
        self._perception = PerceptionParams()
        self._target_gap_m: float | None = None
        self._unknown: collections.Counter[str] = collections.Counter()
        self._t_first: float | None = None
        self._t_last: float | None = None
        self.error: str | None = None

    def on_frame(self, msg: can.Message) -> None:
        dec = self.network.decode(msg)  # outside the lock: the costly part
        t = msg.timestamp
        with self._lock:
            if self._t_first is None:
                self._t_first = t
            self._t_last = t
            if dec is None:
                self._unknown[_label(msg)] += 1
                return
            m = self._messages[dec.name]
            m.frames += 1
            if m.first_t is None:
                m.first_t = t
            m.last_t = t
            if not m.monitor.on_frame(dec, t).usable:
                return
            for signal, ring in self._trended.get(dec.name, ()):
                ring.append((t, dec.signals[signal]))
            if dec.name in self._objects:
                self._target(t)

    def _target(self, t: float) -> None:
        """The gap to the target the ECU's own selection rule picks (at its default calibration) from the
        objects last reported, each within its E2E timeout."""
        def fresh(names):
            for name in names:
                m = self._messages[name].monitor
                if m.value is not None and m.value["Valid"] and t - m.value_t_s <= m.timeout_s:
                    yield m.value
        radar = tuple(radar_object(s) for s in fresh(self._radar))
        camera = tuple(camera_object(s) for s in fresh(self._camera))
        target = select_target(radar, camera, self._perception)
        self._target_gap_m = None if target is None else target.gap_m
        ring = self._trends.get(TARGET_GAP)
        if ring is not None:
            ring.append((t, self._target_gap_m))

    def snapshot(self) -> Snapshot:
        with self._lock:
            return Snapshot(
                messages={n: m.figures() for n, m in self._messages.items()},
                values={n: dict(m.monitor.value) for n, m in self._messages.items() if m.monitor.value is not None},
                trends={k: list(ring) for k, ring in self._trends.items()},
                target_gap_m=self._target_gap_m, unknown=dict(self._unknown),
                t_first=self._t_first, t_last=self._t_last, error=self.error)


def _objects(network: Network, prefix: str, signals: frozenset[str]) -> list[str]:
    """The object-list messages of one sensor, if the network carries them as ``acc.dbc`` does."""
    names = [n for n in network.names if n.startswith(prefix)]
    ok = all(signals <= {s.name for s in network.message(n).signals} for n in names)
    return names if ok else []


def _label(msg: can.Message) -> str:
    """How an id the network does not define is shown: its hex id, and what kind of frame if not data."""
    if msg.is_error_frame:
        return "error frame"
    text = f"0x{msg.arbitration_id:08X}" if msg.is_extended_id else f"0x{msg.arbitration_id:03X}"
    return text + " remote" if msg.is_remote_frame else text


class Receiver:
    """The thread that reads the bus into a :class:`BusState` until :meth:`stop`, or until the bus fails
    (then ``state.error`` says why and ``lost`` is set)."""

    def __init__(self, bus: can.BusABC, state: BusState):
        self.bus, self.state = bus, state
        self.lost = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="monitor-rx", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        recv, on_frame, stop = self.bus.recv, self.state.on_frame, self._stop
        try:
            while not stop.is_set():
                msg = recv(0.1)
                if msg is not None:
                    on_frame(msg)
        except (can.CanError, OSError) as e:
            self.state.error = str(e).splitlines()[0] if str(e) else type(e).__name__
            self.lost.set()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()
