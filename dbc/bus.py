"""Opening a python-can bus from python-can style options, and the embedded bus server.

The embedded bus is python-can-remote's websocket server in front of python-can's
``virtual`` backend: every client gets its own virtual bus on one shared channel,
so frames from one process reach all the others, with no kernel module. It binds
to 127.0.0.1 unless told otherwise.
"""

from __future__ import annotations

import logging
import signal
import sys
from dataclasses import dataclass

import can

from hilbase.errors import UserError

EMBEDDED = "embedded"
VIRTUAL_CHANNEL = "acc-hil"


@dataclass(frozen=True)
class BusSpec:
    """Where to find the bus: a python-can interface and channel, or the embedded server."""

    interface: str
    channel: str | None = None
    bitrate: int | None = None

    @property
    def embedded(self) -> bool:
        return self.interface == EMBEDDED

    def describe(self) -> str:
        return f"interface '{self.interface}', channel '{self.channel}'"

    def args(self) -> list[str]:
        """The same spec as command-line options for a child process."""
        out = ["-i", self.interface]
        if self.channel is not None:
            out += ["-c", str(self.channel)]
        if self.bitrate is not None:
            out += ["-b", str(self.bitrate)]
        return out


def resolve(interface: str | None, channel: str | None, bitrate: int | None) -> BusSpec:
    """Options first, then python-can's own config (CAN_INTERFACE, ~/.canrc, can.ini), then embedded."""
    if interface is None:
        try:
            cfg = can.util.load_config(config={"channel": channel} if channel else None)
        except (can.CanInterfaceNotImplementedError, ValueError, TypeError):
            cfg = None
        if cfg is None or not cfg.get("interface"):
            return BusSpec(EMBEDDED, channel, bitrate)
        interface = cfg["interface"]
        channel = channel if channel is not None else cfg.get("channel")
        bitrate = bitrate if bitrate is not None else cfg.get("bitrate")
    if interface != EMBEDDED and interface not in can.VALID_INTERFACES:
        known = ", ".join(sorted(can.VALID_INTERFACES))
        raise UserError(f"unknown CAN interface '{interface}'; use '{EMBEDDED}' or one of: {known}")
    return BusSpec(interface, channel, bitrate)


def open_bus(spec: BusSpec, **kwargs) -> can.BusABC:
    """Open the bus or raise a one-line UserError naming interface and channel."""
    if spec.embedded:
        raise UserError("this process needs a running bus: start the embedded one with 'acc-hil bus' and pass "
                        "-i remote -c ws://127.0.0.1:PORT/, or use -i socketcan -c vcan0")
    config = dict(kwargs)
    if spec.bitrate is not None:
        config["bitrate"] = spec.bitrate
    try:
        return can.Bus(interface=spec.interface, channel=spec.channel, **config)
    except Exception as e:  # python-can raises many types here; all mean "not reachable"
        reason = str(e).splitlines()[0] if str(e) else type(e).__name__
        hint = ""
        if spec.interface == "socketcan":
            hint = " (create it with: sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0)"
        raise UserError(f"cannot open CAN bus ({spec.describe()}): {reason}{hint}") from None


class EmbeddedServer:
    """The embedded bus in this process; ``url`` is the channel clients pass with ``-i remote``."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0):
        from can_remote.server import RemoteServer  # imported here: only the bus process needs it

        logging.getLogger("can_remote").setLevel(logging.WARNING)
        try:
            self._server = RemoteServer(host, port, interface="virtual", channel=VIRTUAL_CHANNEL,
                                        receive_own_messages=False)
        except OSError as e:
            raise UserError(f"cannot start the embedded bus on {host}:{port}: {e.strerror or e}") from None
        self.url = f"ws://{host}:{self._server.server_port}/"

    def serve_forever(self) -> None:
        """Serve until SIGTERM or SIGINT."""
        def stop(*_):
            raise KeyboardInterrupt
        signal.signal(signal.SIGTERM, stop)
        try:
            self._server.serve_forever(poll_interval=0.1)
        except KeyboardInterrupt:
            pass
        finally:
            self._server.server_close()


def serve(host: str = "127.0.0.1", port: int = 0) -> None:
    """Start the embedded bus, print its URL on one line (for a parent process), serve."""
    server = EmbeddedServer(host, port)
    print(server.url, flush=True)
    sys.stdout.flush()
    server.serve_forever()
