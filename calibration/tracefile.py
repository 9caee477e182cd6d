"""Writing a CAN trace that survives the writer being killed: flushed to disk at least every ``flush_s``.

python-can's writers buffer: its BLF writer keeps up to 128 KiB of frames in
memory before it compresses a container (minutes of this network's traffic), and
the text writers sit behind Python's file buffer. A trace that is only complete
after a clean ``stop()`` loses exactly the part that would explain a crash. This
listener forces a container (BLF) or a buffer flush (ASC, candump log) when the
last one is older than ``flush_s``; what is on disk then reads back with
``can.LogReader`` even if the header was never rewritten.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import can

FLUSH_S = 0.5


class _BLF(can.BLFWriter):
    def flush_now(self) -> None:
        # BLFWriter has no public flush (python-can 4.x): _flush writes the buffered frames as one container,
        # and the header (start time, object count, size) is rewritten so that the file as it stands is a
        # whole BLF, absolute timestamps included, if nothing is ever written after it.
        self._flush()
        end = self.file.tell()
        self.file.seek(0)
        self._write_header(end)
        self.file.seek(end)
        self.file.flush()


class TraceWriter(can.Listener):
    """A python-can listener writing ``path`` in the format of its suffix, flushed every ``flush_s``."""

    def __init__(self, path: str | Path, flush_s: float = FLUSH_S):
        self.path = Path(path)
        self._writer = _BLF(self.path) if self.path.suffix.lower() == ".blf" else can.Logger(str(self.path))
        self._flush_s = flush_s
        self._last = time.monotonic()
        self._dirty = False
        self._lock = threading.Lock()
        self.frames = 0

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            self._writer.on_message_received(msg)
            self.frames += 1
            self._dirty = True
        self.flush_if_due()

    def flush_if_due(self) -> None:
        """Flush if the last flush is older than ``flush_s``; safe to call from any thread."""
        if not self._dirty or time.monotonic() - self._last < self._flush_s:
            return
        with self._lock:
            writer = self._writer
            if isinstance(writer, _BLF):
                writer.flush_now()
            else:
                writer.file.flush()
            self._last, self._dirty = time.monotonic(), False

    def stop(self) -> None:
        with self._lock:
            self._writer.stop()
