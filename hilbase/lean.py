"""Processes that start faster: python-can without asammdf.

``import can`` imports asammdf (and with it pandas: about half a second, a third of
an ECU's start-up) whenever asammdf is installed, only to offer python-can's MF4
reader and writer. No process of this project uses those: the ECU, the simulator
and the bus server never touch MF4, and ``acc-hil`` writes MF4 with asammdf
itself (``acc-hil xcp measure``). So every entry point calls :func:`skip_asammdf`
before anything imports python-can, and code that uses asammdf gets it from
:func:`asammdf`. In such a process python-can's own MF4 reader and writer are
not available; a feature that wants them must import asammdf before python-can.
"""

from __future__ import annotations

import importlib
import sys
from types import ModuleType


def skip_asammdf() -> None:
    """Make python-can take asammdf as not installed (a no-op once python-can is imported)."""
    if "can" not in sys.modules:
        sys.modules.setdefault("asammdf", None)


def asammdf() -> ModuleType:
    """The asammdf package, imported now whether or not :func:`skip_asammdf` hid it from python-can."""
    if "asammdf" in sys.modules and sys.modules["asammdf"] is None:
        del sys.modules["asammdf"]
    return importlib.import_module("asammdf")
