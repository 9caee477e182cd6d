"""``-i embedded``: a python-can bus on the embedded server, registered as an interface plugin.

Any python-can program attaches by name once the package is installed
(``python -m can.viewer -i embedded -c 127.0.0.1:PORT``, ``can.logger``,
``cantools monitor -b embedded -c ...``). A received frame's ``timestamp`` is the
moment it won the bus (the server's clock, as a hardware interface stamps
frames); the bus keeps, per received frame, its latency from the sender's
``send`` to the bus and from the bus to this node's ``recv``, and the gaps per
id (:attr:`EmbeddedBus.stats`).
"""

from __future__ import annotations

import select
import socket
import threading
import time
from collections import deque

import can
from can import BusABC, CanInitializationError, CanOperationError, Message

from embedded_bus import protocol
from embedded_bus.stats import Gaps, Histogram, Largest


def parse_channel(channel: object) -> tuple[str, int]:
    """``HOST:PORT`` (or just ``PORT``, meaning 127.0.0.1) -> (host, port)."""
    text = str(channel or "").strip()
    if text.startswith("tcp://"):
        text = text[len("tcp://"):].rstrip("/")
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = "127.0.0.1", text
    host = host.strip("[]") or "127.0.0.1"
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise CanInitializationError(
            f"embedded bus channel must be HOST:PORT as printed by 'acc-hil bus', got {channel!r}")
    return host, int(port)


class NodeStats:
    """What one node saw of the bus, per received frame: the *relay* latency from the sender's ``send`` to the
    frame winning the bus (the sender's socket, the server, queueing and arbitration), the *delivery* latency
    from the bus to this node's read (how promptly this node reads: a node that drains once per tick adds up
    to a tick here), and the gaps per id."""

    def __init__(self) -> None:
        self.relay = Histogram()
        self.relay_largest = Largest()
        self.delivery = Histogram()
        self.gaps = Gaps()
        self.frames_rx = 0
        self.frames_tx = 0

    def summary(self) -> dict:
        return {"frames_rx": self.frames_rx, "frames_tx": self.frames_tx,
                "relay": self.relay.to_json(), "relay_ms": self.relay.summary_ms(),
                "relay_largest": self.relay_largest.to_json(),
                "delivery": self.delivery.to_json(), "delivery_ms": self.delivery.summary_ms(),
                "gaps": self.gaps.to_json()}


def node_stats(bus: BusABC) -> dict | None:
    """What a bus connection measured, if it is an embedded-bus node (other interfaces measure nothing)."""
    stats = getattr(bus, "stats", None)
    return stats.summary() if isinstance(stats, NodeStats) else None


class EmbeddedBus(BusABC):
    """A node on the embedded bus; ``channel`` is the server's ``HOST:PORT``."""

    def __init__(self, channel: object = None, bitrate: int | None = None, receive_own_messages: bool = False,
                 connect_timeout: float = 5.0, **kwargs: object):
        host, port = parse_channel(channel)
        try:
            sock = socket.create_connection((host, port), timeout=connect_timeout)
        except OSError as e:
            raise CanInitializationError(f"no embedded bus at {host}:{port}: {e.strerror or e}") from None
        try:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            hello = self._read_exactly(sock, protocol.HELLO.size, connect_timeout)
            magic, version, server_bitrate, queue_depth = protocol.HELLO.unpack(hello)
            if magic != protocol.MAGIC or version != protocol.VERSION:
                raise CanInitializationError(f"{host}:{port} is not an acc-hil embedded bus (version {protocol.VERSION})")
            if bitrate is not None and int(bitrate) != server_bitrate:
                raise CanInitializationError(
                    f"the embedded bus at {host}:{port} runs at {server_bitrate} bit/s, not {bitrate}")
        except BaseException:
            sock.close()
            raise
        sock.setblocking(False)
        self._sock = sock
        self._buf = bytearray()
        self._unsent = b""               # the tail of a record a timed-out send left half written
        self._send_lock = threading.Lock()  # records from two sending threads must not interleave
        self._ready: deque[Message] = deque()
        self._own = receive_own_messages
        self.bitrate, self.queue_depth = server_bitrate, queue_depth
        self.channel = f"{host}:{port}"
        self.channel_info = f"acc-hil embedded bus {host}:{port} ({server_bitrate} bit/s)"
        self.stats = NodeStats()
        super().__init__(channel=self.channel, **kwargs)

    @staticmethod
    def _read_exactly(sock: socket.socket, n: int, timeout: float) -> bytes:
        sock.settimeout(timeout)
        data = b""
        while len(data) < n:
            try:
                chunk = sock.recv(n - len(data))
            except socket.timeout:
                raise CanInitializationError("the embedded bus did not answer") from None
            if not chunk:
                raise CanInitializationError("the embedded bus closed the connection")
            data += chunk
        return data

    def send(self, msg: Message, timeout: float | None = None) -> None:
        if msg.is_fd or msg.dlc > 8 or len(msg.data) > 8:
            raise CanOperationError("the embedded bus carries classic CAN frames only (at most 8 data bytes)")
        if msg.is_error_frame:
            raise CanOperationError("the embedded bus does not carry error frames")
        now = time.time()
        word = protocol.pack_id(msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame)
        record = protocol.RECORD.pack(now, 0.0, word, msg.dlc, bytes(msg.data))
        with self._send_lock:
            if self._unsent:
                self._unsent = self._send_all(self._unsent, None)
            self._unsent = self._send_all(record, timeout)
        self.stats.frames_tx += 1
        if self._own:
            own = Message(timestamp=now, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                          is_remote_frame=msg.is_remote_frame, dlc=msg.dlc, data=msg.data, channel=self.channel,
                          is_rx=False)
            self._ready.append(own)

    def _send_all(self, data: bytes, timeout: float | None) -> bytes:
        """Write ``data``; the socket stays non-blocking, since another thread may be receiving. On a timeout
        with nothing written, raise; with part of a record written, return the rest, to go first next time
        (the stream must stay aligned on records)."""
        view = memoryview(data)
        deadline = None if timeout is None else time.monotonic() + timeout
        while view:
            try:
                view = view[self._sock.send(view):]
                continue
            except (BlockingIOError, InterruptedError):
                pass
            except OSError as e:
                raise CanOperationError(f"lost the embedded bus at {self.channel}: {e.strerror or e}") from None
            wait = None if deadline is None else deadline - time.monotonic()
            if wait is not None and wait <= 0:
                if len(view) < len(data):
                    return bytes(view)
                raise CanOperationError(f"the embedded bus at {self.channel} did not take the frame in time")
            select.select([], [self._sock], [], wait)
        return b""

    def _fill(self) -> bool:
        """Read what the socket has; False if the server went away (after taking what came before)."""
        alive = True
        while True:
            try:
                chunk = self._sock.recv(1 << 16)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                alive = False
                break
            if not chunk:
                alive = False
                break
            self._buf += chunk
            if len(chunk) < 1 << 16:
                break
        size = protocol.RECORD.size
        whole = len(self._buf) // size * size
        if whole:
            now = time.time()
            stats = self.stats
            for offset in range(0, whole, size):
                sent, on_bus, word, dlc, data = protocol.RECORD.unpack_from(self._buf, offset)
                frame_id, extended, remote = protocol.unpack_id(word)
                relay = max(0.0, on_bus - sent)
                stats.relay.add(relay)
                stats.relay_largest.add(relay, on_bus)
                stats.delivery.add(max(0.0, now - on_bus))
                stats.gaps.add(frame_id, on_bus)
                stats.frames_rx += 1
                self._ready.append(Message(timestamp=on_bus, arbitration_id=frame_id, is_extended_id=extended,
                                           is_remote_frame=remote, dlc=dlc, data=data[:dlc],
                                           channel=self.channel, is_rx=True))
            del self._buf[:whole]
        return alive

    def _recv_internal(self, timeout: float | None) -> tuple[Message | None, bool]:
        if self._ready:
            return self._ready.popleft(), False
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            wait = None if deadline is None else max(0.0, deadline - time.monotonic())
            try:
                readable, _, _ = select.select([self._sock], [], [], wait)
            except InterruptedError:
                readable = []
            except (OSError, ValueError):  # closed under us (shutdown from another thread)
                raise CanOperationError(f"the embedded bus connection to {self.channel} is closed") from None
            alive = self._fill() if readable else True
            if self._ready:
                return self._ready.popleft(), False
            if not alive:
                raise CanOperationError(f"the embedded bus at {self.channel} went away")
            if deadline is not None and time.monotonic() >= deadline:
                return None, False

    def fileno(self) -> int:
        return self._sock.fileno()

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        super().shutdown()
        self._sock.close()

    @staticmethod
    def _detect_available_configs() -> list[can.typechecking.AutoDetectedConfig]:
        return []  # a server is found by its channel (printed by 'acc-hil bus'), not by probing ports
