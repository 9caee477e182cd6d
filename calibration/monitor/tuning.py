"""Stepping calibration parameters through XCP while watching the bus: what is offered, by how much, the log.

One worker thread owns the XCP session (a master has one request out at a
time); the key thread only queues steps, so a slow or silent ECU never holds up
the view or the keys. A step asks the ECU for the current value plus or minus
the step and reads the parameter back: the range check is the ECU's, and a
refused step is shown with the ECU's reason, never clamped here. Every step,
accepted or refused, is a :class:`Change`: a line in the changes panel, in
``--log`` and in ``--json-out``.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from dataclasses import asdict, dataclass
from datetime import datetime
from typing import IO

from a2l.layout import LAYOUT
from hilbase.errors import UserError

DEFAULT_PARAMS = ("switching.t_safety", "switching.buffer_mps2", "spacing.d0_m", "cruise.k_speed_per_s")
STEP_SHARE = 0.01  # default step: this share of the declared range


@dataclass(frozen=True)
class Offered:
    """A parameter the keys can step: its declared range and its step, in its own unit."""

    name: str
    unit: str
    lo: float
    hi: float
    step: float | int


def offer(names: tuple[str, ...], step: float | None) -> list[Offered]:
    """The parameters to offer, checked against the ECU's memory image; UserError for a name it does not hold
    or a value that is not a number."""
    out = []
    for name in dict.fromkeys(names):
        c = LAYOUT.characteristic(name)
        if c.pytype not in (float, int):
            raise UserError(f"'{name}' is one of {', '.join(c.choices)}: only numbers can be stepped")
        lo, hi = c.limits()
        s = STEP_SHARE * (hi - lo) if step is None else step
        out.append(Offered(name, c.unit, lo, hi, max(1, round(s)) if c.pytype is int else s))
    return out


@dataclass(frozen=True)
class Change:
    """One step: what the parameter held, what was asked, and what the ECU then held, or why it refused."""

    t: float        # epoch seconds
    name: str
    old: float | int | None
    asked: float | int | None
    held: float | int | None
    error: str | None = None

    def line(self) -> str:
        when = datetime.fromtimestamp(self.t).isoformat(timespec="milliseconds")
        if self.error is not None:
            return f"{when} {self.name} {_text(self.old)} -> {_text(self.asked)}: refused: {self.error}"
        return f"{when} {self.name} {_text(self.old)} -> {_text(self.held)}"


def _text(v) -> str:
    return "?" if v is None else f"{v:.7g}"


def stepped(value: float | int, step: float | int, sign: int) -> float | int:
    """``value`` moved one step, rounded a few digits below the step (no binary noise like 1.1300000000000001)."""
    if isinstance(value, int) and isinstance(step, int):
        return value + sign * step
    return round(value + sign * step, max(0, 3 - math.floor(math.log10(abs(step)))))


class Tuner:
    """Context manager: reads the offered parameters, then steps them on :meth:`key` until closed."""

    def __init__(self, session, offered: list[Offered], log: IO[str] | None):
        self.session, self.offered, self._log = session, offered, log
        self.selected = 0
        self._lock = threading.Lock()
        self._values: dict[str, float | int | None] = {}
        self._changes: list[Change] = []
        self._steps: queue.Queue[tuple[Offered, int]] = queue.Queue()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="monitor-xcp", daemon=True)

    def __enter__(self) -> Tuner:
        self._values = dict(self.session.read([p.name for p in self.offered]))  # refused: the command's error
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()

    def key(self, key: str) -> None:
        """The monitor's keys: up/down (k/j) select, +/right and -/left step the selected parameter."""
        n = len(self.offered)
        if key in ("up", "k"):
            self.selected = (self.selected - 1) % n
        elif key in ("down", "j"):
            self.selected = (self.selected + 1) % n
        elif key in ("+", "right", "-", "left"):
            self._steps.put((self.offered[self.selected], 1 if key in ("+", "right") else -1))

    def values(self) -> dict[str, float | int | None]:
        with self._lock:
            return dict(self._values)

    def changes(self) -> list[Change]:
        with self._lock:
            return list(self._changes)

    def summary(self) -> dict:
        """For ``--json-out``: the values last read and every change."""
        return {"parameters": self.values(), "changes": [asdict(c) for c in self.changes()]}

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                p, sign = self._steps.get(timeout=0.1)
            except queue.Empty:
                continue
            self._record(self._step(p, sign))

    def _step(self, p: Offered, sign: int) -> Change:
        session = self.session
        old = self.values().get(p.name)
        if old is None:  # the last read-back failed: read before stepping from it
            try:
                old = session.read([p.name])[p.name]
            except UserError as e:
                return Change(time.time(), p.name, None, None, None, f"cannot read it: {e}")
        asked = stepped(old, p.step, sign)
        try:
            held, error = session.write(p.name, asked), None
        except UserError as e:
            held, error = None, str(e)
        try:
            now = session.read([p.name])[p.name]
        except UserError:
            now = None  # shown as unknown until the next step reads it
        with self._lock:
            self._values[p.name] = now
        return Change(time.time(), p.name, old, asked, held, error)

    def _record(self, change: Change) -> None:
        with self._lock:
            self._changes.append(change)
        if self._log is not None:
            self._log.write(change.line() + "\n")
            self._log.flush()  # a line per change as it happens, whatever ends the monitor later
