"""The embedded CAN bus: a bus server on loopback TCP and a python-can interface (``-i embedded``).

It needs no kernel module, works on any OS with Python, carries no more than its
bitrate allows and arbitrates by id (:mod:`embedded_bus.model`). The boxes never
import it: they open ``can.Bus(interface="embedded", channel=...)`` through
python-can's plugin entry point, like any other interface.
"""

from embedded_bus.client import EmbeddedBus

__all__ = ["EmbeddedBus"]
