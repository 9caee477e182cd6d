"""Opening a python-can bus from python-can style options.

``-i embedded`` is this project's own bus (:mod:`embedded_bus`, a python-can
interface plugin): with a channel it is a running server's ``HOST:PORT``; without
one, ``acc-hil run`` starts a server on 127.0.0.1 and a free port.
"""

from __future__ import annotations

from dataclasses import dataclass

import can

from hilbase.errors import UserError

EMBEDDED = "embedded"


@dataclass(frozen=True)
class BusSpec:
    """Where to find the bus: a python-can interface and channel (``embedded`` without one: start a server)."""

    interface: str
    channel: str | None = None
    bitrate: int | None = None

    @property
    def needs_server(self) -> bool:
        return self.interface == EMBEDDED and self.channel is None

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
    if interface not in can.VALID_INTERFACES:
        known = ", ".join(sorted(can.VALID_INTERFACES))
        raise UserError(f"unknown CAN interface '{interface}'; known: {known}")
    return BusSpec(interface, channel, bitrate)


def open_bus(spec: BusSpec, **kwargs) -> can.BusABC:
    """Open the bus or raise a one-line UserError naming interface and channel."""
    if spec.needs_server:
        raise UserError("this process needs a running bus: start the embedded one with 'acc-hil bus' and pass "
                        "-i embedded -c 127.0.0.1:PORT, or use -i socketcan -c vcan0")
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
