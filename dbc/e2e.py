"""E2E receive side: the per-frame sequence check and the supervision state machine of one input.

Both boxes supervise what they receive the same way (the ECU its sensor and
driver frames, the simulator's actuator interface the ECU's commands), so this
lives with the network. It follows the AUTOSAR E2E library's intent, in our own
small form:

- **Per frame** (:class:`Check`, like E2E_P02Check): the CRC and the DBC ranges
  (:meth:`dbc.Network.decode`), then the alive counter. The counter may advance
  by as many frames as the time since the last in-sequence frame explains, plus
  ``max_delta_counter`` (AUTOSAR grows MaxDeltaCounter on every read without new
  data; this is the same rule in time). A repeat is a frozen sender; a counter
  a few behind the last is a late (reordered or replayed) frame, dropped with
  the sequence kept; any other jump is a wrong sequence: frames lost beyond what
  time explains, a replay, or a second sender on the id. After a wrong sequence
  the receiver follows the new sequence but uses no data until ``sync_frames``
  frames in a row were in it (SyncCounterInit). A 4-bit counter cannot tell
  behind from ahead once a silence explains a dozen frames or more: then any
  jump is taken as frames lost.
- **Per input** (:class:`Validity`, like the E2E state machine): VALID; DEGRADED
  after a single late or bad frame, the last good value still used; INVALID when
  the last good frame is older than the timeout (``timeout_cycles`` of the
  input's cycle, at least ``min_timeout_s``), or when the last
  ``window_frames`` frames hold more than ``max_window_errors`` errors. The
  error latch opens again only once the whole window is clean: a persistent
  second sender keeps the input invalid until it is consistent again.

Time is the receiver's *supervision clock*, which must not run while the
receiver itself is held up: an input that is old only because the receiver (or
the whole machine) was stalled is not its sender's fault (see
:class:`acc_ecu.node.EcuNode` and :class:`vehicle_sim.node.SimNode`).

E2E is integrity, not authentication: the data IDs are in the public DBC, so a
second sender can always produce valid CRCs. What it cannot do beside a live
sender is keep one consistent counter sequence, and that is what is detected.
"""

from __future__ import annotations

import collections
import enum
from dataclasses import dataclass

from dbc import Decoded, Integrity
from hilbase.errors import UserError
from hilbase.params import param


class Check(enum.Enum):
    """Outcome of the E2E check of one received frame."""

    OK = "ok"                          # counter +1 (or the first frame)
    OK_SOME_LOST = "ok-some-lost"      # counter ahead by no more than elapsed time explains
    SYNC = "sync"                      # in sequence again after a wrong sequence, not trusted yet
    REPEATED = "repeated"              # counter unchanged: a frozen sender, or a duplicate
    OLD = "old"                        # counter a little behind: a late or replayed frame; the sequence stays
    WRONG_SEQUENCE = "wrong-sequence"  # counter jump time does not explain: replay, second sender, burst loss
    CRC_ERROR = "crc"
    OUT_OF_RANGE = "out-of-range"      # CRC fine, but a signal outside its DBC range

    @property
    def usable(self) -> bool:
        return self is Check.OK or self is Check.OK_SOME_LOST

    @property
    def error(self) -> bool:
        return self in _ERRORS


_BEHIND = 4  # a counter up to this many behind the last is an old frame arriving late, not a new sequence
_ERRORS = frozenset({Check.REPEATED, Check.OLD, Check.WRONG_SEQUENCE, Check.CRC_ERROR, Check.OUT_OF_RANGE})


class Validity(enum.IntEnum):
    MISSING = 0   # nothing usable received yet
    VALID = 1
    DEGRADED = 2  # a frame late or bad: the last good value is still used, for no longer than the timeout
    INVALID = 3   # lost (timeout) or persistently failing E2E: do not use


class Reason(enum.Enum):
    NONE = "none"
    MISSING = "missing"
    LATE = "late"
    TIMEOUT = "timeout"
    CRC = "crc"
    REPEATED = "repeated"
    SEQUENCE = "sequence"
    RANGE = "range"


_REASON_OF = {Check.CRC_ERROR: Reason.CRC, Check.REPEATED: Reason.REPEATED,
              Check.WRONG_SEQUENCE: Reason.SEQUENCE, Check.SYNC: Reason.SEQUENCE, Check.OLD: Reason.SEQUENCE,
              Check.OUT_OF_RANGE: Reason.RANGE}


@dataclass(frozen=True)
class SupervisionParams:
    """How a receiver judges one input; every time is in cycles of that input's own ``GenMsgCycleTime``."""

    late_cycles: float = param(1.5, 1.0, 10.0, "cycles",
                               "no new good frame for this long: the input is degraded (its last value still used)")
    timeout_cycles: float = param(3.0, 1.5, 20.0, "cycles",
                                  "no new good frame for this long: the input is lost (ECU: FAULT; actuators: "
                                  "fallback) ...")
    min_timeout_s: float = param(0.1, 0.0, 1.0, "s",
                                 "... but never sooner than this: a bench PC or a shared VM holds one process up "
                                 "for tens of milliseconds now and then")
    max_delta_counter: int = param(1, 1, 14, "frames",
                                   "the counter may run ahead by this many more frames than elapsed time explains")
    sync_frames: int = param(2, 0, 14, "frames",
                             "after a wrong sequence, in-sequence frames checked before data is used again")
    window_frames: int = param(16, 2, 256, "frames", "E2E errors are counted over this many received frames")
    max_window_errors: int = param(2, 0, 255, "frames",
                                   "more errors than this in the window: invalid until the window is clean")

    def check(self) -> None:
        if self.timeout_cycles <= self.late_cycles:
            raise UserError(f"'timeout_cycles' = {self.timeout_cycles} must be above 'late_cycles' = "
                            f"{self.late_cycles}")
        if self.max_window_errors >= self.window_frames:
            raise UserError(f"'max_window_errors' = {self.max_window_errors} must be below 'window_frames' = "
                            f"{self.window_frames}")


def timeout_s(cycle_s: float, p: SupervisionParams) -> float:
    """How long an input of this cycle may go without a good frame before it is lost."""
    return max(p.timeout_cycles * cycle_s, p.min_timeout_s, p.late_cycles * cycle_s)


@dataclass(frozen=True, slots=True)
class Transition:
    """An input's validity changed (at the receiver's supervision time)."""

    t_s: float
    name: str
    validity: Validity
    reason: Reason


class InputMonitor:
    """Supervision of one received message: feed every frame to :meth:`on_frame`, ask :meth:`evaluate` per cycle."""

    def __init__(self, name: str, cycle_s: float, params: SupervisionParams = SupervisionParams()):
        self.name, self.cycle_s = name, cycle_s
        self._window: collections.deque[Check] = collections.deque(maxlen=params.window_frames)
        self.retune(params)
        self.value: dict[str, float] | None = None  # signals of the last usable frame
        self.value_t_s: float | None = None
        self._counter: int | None = None   # the sequence being followed
        self._counter_t_s = 0.0
        self._sync_left = 0
        self._errors = 0
        self._latched = False
        self.last_check: Check | None = None
        self.counts: collections.Counter[Check] = collections.Counter()
        self.validity, self.reason = Validity.MISSING, Reason.MISSING
        self.transitions: list[Transition] = []

    def retune(self, params: SupervisionParams) -> None:
        """Supervise by these parameters from now on, keeping what was seen (a calibration change while running)."""
        self.p = params
        # a hair over, so that an age of exactly k cycles (sums of float ticks) is not past a k-cycle limit
        self.late_s = params.late_cycles * self.cycle_s + 1e-9
        self.timeout_s = timeout_s(self.cycle_s, params) + 1e-9
        if self._window.maxlen != params.window_frames:
            self._window = collections.deque(self._window, maxlen=params.window_frames)
            self._errors = sum(1 for c in self._window if c.error)
            if self._errors > params.max_window_errors:
                self._latched = True
            elif self._errors == 0 and len(self._window) == self._window.maxlen:
                self._latched = False

    def on_frame(self, dec: Decoded, now_s: float) -> Check:
        """Check one frame of this message; keep its signals if usable."""
        check = self._check(dec, now_s)
        self.counts[check] += 1
        self.last_check = check
        window = self._window
        if len(window) == window.maxlen and window[0].error:
            self._errors -= 1
        window.append(check)
        if check.error:
            self._errors += 1
            if self._errors > self.p.max_window_errors:
                self._latched = True
        elif self._latched and self._errors == 0 and len(window) == window.maxlen:
            self._latched = False
        if check.usable:
            self.value, self.value_t_s = dec.signals, now_s
        return check

    def _check(self, dec: Decoded, now_s: float) -> Check:
        if dec.integrity is Integrity.CRC_ERROR:
            return Check.CRC_ERROR
        last = self._counter
        if last is None:
            self._counter, self._counter_t_s = dec.counter, now_s
            return Check.OUT_OF_RANGE if dec.integrity is Integrity.OUT_OF_RANGE else Check.OK
        delta = (dec.counter - last) & 0x0F
        if delta == 0:
            return Check.REPEATED
        explained = int((now_s - self._counter_t_s) / self.cycle_s + 0.5)
        if delta > explained + self.p.max_delta_counter and explained < 15:
            if delta >= 16 - _BEHIND:  # a frame from just before the last one: drop it, keep the sequence
                return Check.OLD
            self._counter, self._counter_t_s = dec.counter, now_s
            self._sync_left = self.p.sync_frames
            return Check.WRONG_SEQUENCE
        self._counter, self._counter_t_s = dec.counter, now_s
        if dec.integrity is Integrity.OUT_OF_RANGE:
            return Check.OUT_OF_RANGE  # in sequence, but its content is not to be used
        if self._sync_left:
            self._sync_left -= 1
            return Check.SYNC
        return Check.OK if delta == 1 else Check.OK_SOME_LOST

    def evaluate(self, now_s: float) -> tuple[Validity, Reason]:
        """This input's validity at ``now_s`` (recorded in :attr:`transitions` when it changes)."""
        last = self.last_check
        failing = _REASON_OF.get(last) if last is not None else None
        if self._latched:
            verdict = Validity.INVALID, self._dominant_error()
        elif self.value_t_s is None:
            verdict = Validity.MISSING, failing or Reason.MISSING
        else:
            age = now_s - self.value_t_s
            if age > self.timeout_s:
                verdict = Validity.INVALID, failing or Reason.TIMEOUT
            elif failing is not None:
                verdict = Validity.DEGRADED, failing
            elif age > self.late_s:
                verdict = Validity.DEGRADED, Reason.LATE
            else:
                verdict = Validity.VALID, Reason.NONE
        if verdict != (self.validity, self.reason):
            self.validity, self.reason = verdict
            self.transitions.append(Transition(now_s, self.name, *verdict))
        return verdict

    def checks_json(self) -> dict[str, int]:
        """How many frames had each check outcome, for a run's record."""
        return {c.value: k for c, k in self.counts.items()}

    def _dominant_error(self) -> Reason:
        errors = collections.Counter(c for c in self._window if c.error)
        return _REASON_OF[errors.most_common(1)[0][0]] if errors else Reason.SEQUENCE
