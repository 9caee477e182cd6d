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
    """A python-can listener writing ``path`` in the format of its suffix, flushed every ``flush_s``.

    The flushes run in a thread of their own: never in the main thread, where a signal (Ctrl-C, a
    SIGTERM handler) could interrupt one half-way and leave the file position in the header.
    """

    def __init__(self, path: str | Path, flush_s: float = FLUSH_S):
        self.path = Path(path)
        self._writer = _BLF(self.path) if self.path.suffix.lower() == ".blf" else can.Logger(str(self.path))
        self._dirty = False
        self._lock = threading.Lock()
        self._stopped = threading.Event()
        self._flusher = threading.Thread(target=self._flush_every, args=(flush_s,), name="trace-flush", daemon=True)
        self._flusher.start()

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            self._writer.on_message_received(msg)
            self._dirty = True

    def _flush_every(self, flush_s: float) -> None:
        while not self._stopped.wait(flush_s):
            with self._lock:
                if not self._dirty:
                    continue
                writer = self._writer
                if isinstance(writer, _BLF):
                    writer.flush_now()
                else:
                    writer.file.flush()
                self._dirty = False

    def stop(self) -> None:
        self._stopped.set()
        self._flusher.join()
        with self._lock:
            self._writer.stop()
