"""Single key presses from the terminal, read in a thread, for the monitor's selection and stepping.

While open, the terminal is in cbreak mode (each key at once, no echo into the
view; Ctrl-C still interrupts), and its settings are restored on close however
the monitor ends. When stdin is not a terminal there are no keys.
"""

from __future__ import annotations

import os
import select
import sys
import termios
import threading
import tty
from collections.abc import Callable

# cursor keys as terminals send them, in normal and in application cursor mode
_SEQUENCES = {"\x1b[A": "up", "\x1b[B": "down", "\x1b[C": "right", "\x1b[D": "left",
              "\x1bOA": "up", "\x1bOB": "down", "\x1bOC": "right", "\x1bOD": "left"}


def parse(text: str) -> list[str]:
    """Key names in what one read returned: ``up``/``down``/``left``/``right`` for cursor keys, else the
    character itself; any other escape sequence (function keys, page up, ...) is skipped whole."""
    keys, i = [], 0
    while i < len(text):
        if text[i] != "\x1b":
            keys.append(text[i])
            i += 1
            continue
        j = i + 1
        if j < len(text) and text[j] in "[O":  # CSI or SS3: parameters, then one final byte @..~
            j += 1
            while j < len(text) and not "@" <= text[j] <= "~":
                j += 1
            j += 1
        if text[i:j] in _SEQUENCES:
            keys.append(_SEQUENCES[text[i:j]])
        i = j
    return keys


class Keys:
    """Context manager: calls ``on_key(name)`` from its own thread for every key pressed while open."""

    def __init__(self, on_key: Callable[[str], None]):
        self.on_key = on_key
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._saved: list | None = None
        self._fd = -1

    def __enter__(self) -> Keys:
        stdin = sys.stdin
        if stdin is None or not stdin.isatty():
            return self
        self._fd = stdin.fileno()
        self._saved = termios.tcgetattr(self._fd)
        tty.setcbreak(self._fd)
        self._thread = threading.Thread(target=self._run, name="monitor-keys", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self._fd], [], [], 0.1)
            if not ready:
                continue
            try:
                data = os.read(self._fd, 64)
            except OSError:  # the terminal went away
                return
            if not data:
                return
            for key in parse(data.decode(errors="replace")):
                self.on_key(key)

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        if self._saved is not None:
            termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)
