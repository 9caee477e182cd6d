"""Children that end with their parent, however the parent ends (SIGKILL included).

The parent makes a pipe and keeps its write end; each child inherits the read
end (its number in ``ACC_HIL_LIFELINE_FD``) and watches it from a thread. The
kernel closes the write end when the parent dies, so the child reads EOF at
once, sends itself SIGTERM (its normal, clean shutdown: stats and truth written,
bus closed) and, should that hang, exits hard after a grace period. A pipe
rather than Linux's ``PR_SET_PDEATHSIG``: it works on every POSIX system and
has no race between fork and the call that would arm it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time

ENV = "ACC_HIL_LIFELINE_FD"
GRACE_S = 3.0


class Lifeline:
    """Parent side: pass :meth:`popen_kwargs` to every child; the children die with this process."""

    def __init__(self) -> None:
        self._read, self._write = os.pipe()  # both non-inheritable; Popen's pass_fds hands the read end on

    def popen_kwargs(self) -> dict:
        """For Popen: the read end, and a session of its own, so that a terminal's Ctrl-C reaches only the
        parent, which then stops its children in order (the simulator first, the bus last)."""
        return {"pass_fds": (self._read,), "env": {**os.environ, ENV: str(self._read)}, "start_new_session": True}

    def close(self) -> None:
        """Cut the line on purpose (the children then stop), and free both ends; once."""
        for fd in (self._write, self._read):
            if fd >= 0:
                os.close(fd)
        self._read = self._write = -1


def watch_parent() -> None:
    """Child side: if started with a lifeline, stop this process when the parent dies. Call once, early."""
    fd = os.environ.pop(ENV, None)
    if fd is None or not fd.isdigit():
        return

    def watch() -> None:
        try:
            while os.read(int(fd), 1):
                pass
        except OSError:
            pass
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(GRACE_S)
        os._exit(1)

    threading.Thread(target=watch, name="lifeline", daemon=True).start()


def exited_by(proc: subprocess.Popen) -> str:
    """'exit status 3' or 'signal SIGKILL', for error lines naming how a child ended."""
    rc = proc.returncode
    if rc is None:
        return "still running"
    if rc < 0:
        try:
            return f"signal {signal.Signals(-rc).name}"
        except ValueError:
            return f"signal {-rc}"
    return f"exit status {rc}"
