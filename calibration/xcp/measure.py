"""Synchronous measurement: one DAQ list at the ECU's tick event, through pyxcp, into MF4 or CSV.

The list carries the ECU's own timestamp (µs, the tick it was sampled in), so
the time axis is the ECU's, whatever the bus and the host did in between; pyxcp
starts it at 0 with the first sample (measure ``tick`` for the ECU's tick count). MF4 is
written with asammdf (one channel group, each signal with its unit), CSV with
``time_s`` then one column per name.
"""

from __future__ import annotations

import csv
import logging
import os
import signal as signals
import threading
import time
from pathlib import Path

import numpy as np

from a2l.layout import Item, Layout
from calibration.xcp.session import XcpSession
from hilbase import lean
from hilbase.errors import UserError

FORMATS = (".mf4", ".csv")
_PYXCP_TYPE = {"f32": "F32", "u8": "U8", "i32": "I32", "u32": "U32"}


def _policy_class():
    from pyxcp.daq_stim import DaqOnlinePolicy

    class Collect(DaqOnlinePolicy):
        """Keeps every sample: (ECU time in s, values in the list's order)."""

        def __init__(self, daq_lists, names: list[str]):
            # with a logger given, pyxcp does not look for its application (which parses sys.argv)
            super().__init__(daq_lists, logger=logging.getLogger("pyxcp.daq"))
            self.pid_off = False   # ... nor reads PID_OFF from it: DTOs carry their PID here
            self._names = names
            self.times_s: list[float] = []
            self.rows: list[list[float]] = []
            self._lock = threading.Lock()

        def finalize(self) -> None:
            pass

        def initialize(self) -> None:
            # pyxcp packs the entries into ODTs by size: its payload comes in that order, its headers name it
            headers = [h[0] for h in self.daq_lists[0].headers]
            self._order = [headers.index(n) for n in self._names]

        def on_daq_list(self, daq_list: int, timestamp0: int, timestamp1: int, payload: list) -> None:
            with self._lock:
                self.times_s.append(timestamp1 * 1e-9)
                self.rows.append([payload[k] for k in self._order])

        def snapshot(self) -> tuple[np.ndarray, np.ndarray]:
            with self._lock:
                return np.asarray(self.times_s), np.asarray(self.rows, dtype=float)

    return Collect


def check_output(path: Path) -> None:
    if path.suffix.lower() not in FORMATS:
        raise UserError(f"{path}: measure writes {' or '.join(FORMATS)}, chosen by the extension")
    if not path.parent.is_dir():
        raise UserError(f"{path.parent}: no such directory")


def daq_policy(layout: Layout, names: list[str], prescaler: int = 1):
    """A pyxcp DAQ policy for one list of ``names`` at the tick event, which keeps every sample; and the items."""
    from pyxcp.daq_stim import DaqList

    items = [layout.item(n) for n in names]
    daq = DaqList(name="acc_hil", event_num=0, stim=False, enable_timestamps=True, priority=0, prescaler=prescaler,
                  measurements=[(i.name, i.address, 0, _PYXCP_TYPE[i.kind]) for i in items])
    return _policy_class()([daq], [i.name for i in items]), items


def measure(session_kwargs: dict, layout: Layout, names: list[str], duration_s: float, prescaler: int = 1,
            progress=None) -> tuple[np.ndarray, np.ndarray, list[Item], str | None]:
    """Measure ``names`` at every ``prescaler``-th tick for ``duration_s`` (until Ctrl-C: then what came so far).
    (ECU times in s, samples x names, the items, why it stopped early or None: "Ctrl-C", or the lost ECU or bus)."""
    policy, items = daq_policy(layout, names, prescaler)
    interrupted = None
    with XcpSession(policy=policy, **session_kwargs) as s:
        s._call(policy.setup, what="DAQ set-up")
        s._call(policy.start, what="DAQ start")
        t0 = time.monotonic()
        try:
            while (left := duration_s - (time.monotonic() - t0)) > 0:
                time.sleep(min(0.1, left))
                if progress is not None:
                    progress(min(duration_s, time.monotonic() - t0))
        except KeyboardInterrupt:
            interrupted = "Ctrl-C"
            signals.signal(signals.SIGINT, signals.SIG_IGN)  # a second Ctrl-C must not cut the stop short
        try:
            s._call(policy.stop, what="DAQ stop")
        except UserError as e:   # the ECU or the bus went away: what was measured is still worth keeping
            interrupted = str(e)
        finally:
            signals.signal(signals.SIGINT, signals.default_int_handler)
    times, rows = policy.snapshot()
    return times, rows.reshape(len(times), len(items)), items, interrupted


def write(path: Path, times_s: np.ndarray, rows: np.ndarray, items: list[Item]) -> None:
    """Write the file whole or not at all (through a temporary file beside it)."""
    part = path.with_name(f"{path.stem}.part{path.suffix}")
    try:
        _write(part, path.suffix.lower(), times_s, rows, items)
        os.replace(part, path)
    finally:
        part.unlink(missing_ok=True)


def _write(path: Path, kind: str, times_s: np.ndarray, rows: np.ndarray, items: list[Item]) -> None:
    if kind == ".csv":
        with path.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["time_s", *(i.name for i in items)])
            for t, row in zip(times_s, rows):
                w.writerow([f"{t:.6f}", *(f"{v:.9g}" for v in row)])
        return
    mdf4 = lean.asammdf()
    mdf = mdf4.MDF(version="4.10")
    mdf.append([mdf4.Signal(samples=rows[:, k].astype(np.float32 if i.kind == "f32" else np.int64),
                       timestamps=times_s, name=i.name, unit=i.unit, comment=i.doc) for k, i in enumerate(items)],
               comment="acc-hil xcp measure: DAQ at the ECU's tick event")
    mdf.save(path, overwrite=True)
