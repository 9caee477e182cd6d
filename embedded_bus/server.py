"""The embedded bus server: one process that is the bus, on loopback TCP, for any number of nodes.

One thread, one ``select`` loop, no per-client threads (they are what made a
Python relay's latency tail long: every frame crossed a thread hand-off and the
GIL). Each node's frames enter its transmit queue in :class:`~embedded_bus.model.BusModel`
as they are read; when a frame wins the bus it is stamped with the time and
written to every other node. Sockets have ``TCP_NODELAY`` (no Nagle batching)
and are read until empty on every wake-up, so the kernel holds no backlog: what
the bitrate cannot carry is dropped at the sender's queue, as on a real bus.

A node that reads too slowly loses frames at its own receive buffer (counted),
never the bus for the others.
"""

from __future__ import annotations

import itertools
import select
import signal
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path

from embedded_bus import protocol
from embedded_bus.model import DEFAULT_BITRATE, DEFAULT_QUEUE_DEPTH, BusModel
from embedded_bus.stats import Gaps, Histogram, episodes_json
from hilbase.usage import Usage, write_json

_READ_CHUNK = 1 << 16
_RX_BUFFER_FRAMES = 4096           # per node: frames waiting to be written to a slow reader
_LATE_WAKE_S = 0.005               # a scheduled hand-over this late is logged as a server stall
_IDLE_POLL_S = 0.1                 # how often an idle server looks at its stop flag
_RCVBUF_BYTES = 32 * 1024          # about 1000 frames: a few ms of reading


@dataclass
class _Node:
    key: int  # never reused (file descriptors are): the bus model's source of this node's frames
    sock: socket.socket
    name: str
    inbuf: bytearray = field(default_factory=bytearray)
    outbuf: bytearray = field(default_factory=bytearray)
    frames_in: int = 0
    frames_out: int = 0
    rx_overruns: int = 0


class EmbeddedServer:
    """Bind, accept nodes, be the bus until :meth:`stop` (or SIGTERM/SIGINT in :meth:`serve_forever`)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0, bitrate: int = DEFAULT_BITRATE,
                 queue_depth: int = DEFAULT_QUEUE_DEPTH):
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._listen = socket.socket(family, socket.SOCK_STREAM)
        # A small receive buffer (inherited by every accepted node) pushes back on a node that sends faster
        # than the server reads, as a full transmit buffer does, instead of hiding seconds of frames in the
        # kernel that would outlive a flood.
        self._listen.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _RCVBUF_BYTES)
        try:
            self._listen.bind((host, port))
            self._listen.listen()
        except OSError:
            self._listen.close()
            raise
        self._listen.setblocking(False)
        self.host, self.port = self._listen.getsockname()[:2]
        self.bitrate, self.queue_depth = bitrate, queue_depth
        self.model: BusModel[bytes, int] = BusModel(bitrate, queue_depth)
        self._nodes: dict[socket.socket, _Node] = {}
        self._by_key: dict[int, _Node] = {}
        self._keys = itertools.count(1)
        self._gone: list[_Node] = []
        self._hello = protocol.HELLO.pack(protocol.MAGIC, protocol.VERSION, bitrate, queue_depth)
        self._stopping = False
        self.queue_delay = Histogram()
        self.arrival_gaps, self.bus_gaps = Gaps(), Gaps()
        self.late_wakes: list[tuple[float, float]] = []  # (epoch s, lateness s)
        self.usage = Usage()

    @property
    def channel(self) -> str:
        """What nodes pass as ``-c`` with ``-i embedded``."""
        return f"{self.host}:{self.port}"

    def stop(self, *_) -> None:
        self._stopping = True

    def serve_forever(self) -> None:
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self.stop)
        try:
            while not self._stopping:
                self._once()
        finally:
            for node in list(self._nodes.values()):
                node.sock.close()
            self._listen.close()

    def _once(self) -> None:
        now = time.monotonic()
        nxt = self.model.next_start_s()
        timeout = _IDLE_POLL_S if nxt is None else min(_IDLE_POLL_S, max(0.0, nxt - now))
        readers = [self._listen, *(n.sock for n in self._nodes.values())]
        writers = [n.sock for n in self._nodes.values() if n.outbuf]
        try:
            readable, writable, _ = select.select(readers, writers, [], timeout)
        except InterruptedError:  # a signal: look at the stop flag
            return
        now = time.monotonic()
        if nxt is not None and now - nxt > _LATE_WAKE_S:  # logged by when the stall began
            self.late_wakes.append((time.time() - (now - nxt), now - nxt))
            del self.late_wakes[:-1000]
        for sock in readable:
            if sock is self._listen:
                self._accept()
            elif sock in self._nodes:
                self._read(self._nodes[sock], now)
        self._hand_over(time.monotonic())
        for node in list(self._nodes.values()):
            if node.outbuf:
                self._write(node)

    def _accept(self) -> None:
        """One connection; anything going wrong with it (reset before accept, no fds left) costs only it."""
        try:
            sock, peer = self._listen.accept()
        except OSError:
            return
        try:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.setblocking(False)
        except OSError:
            sock.close()
            return
        node = _Node(next(self._keys), sock, f"{peer[0]}:{peer[1]}")
        node.outbuf += self._hello
        self._nodes[sock] = node
        self._by_key[node.key] = node

    def _drop(self, node: _Node) -> None:
        self._nodes.pop(node.sock, None)
        self._by_key.pop(node.key, None)
        node.sock.close()
        self._gone.append(node)
        del self._gone[:-100]

    def _read(self, node: _Node, now: float) -> None:
        closed = False
        while True:
            try:
                chunk = node.sock.recv(_READ_CHUNK)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                closed = True
                break
            if not chunk:
                closed = True
                break
            node.inbuf += chunk
            if len(chunk) < _READ_CHUNK:
                break
        size = protocol.RECORD.size
        whole = len(node.inbuf) // size * size
        if whole:  # what arrived before a disconnect still goes on the bus
            wall = time.time()
            for offset in range(0, whole, size):
                record = bytes(node.inbuf[offset:offset + size])
                sent, _, word, dlc, _ = protocol.RECORD.unpack(record)
                frame_id, extended, _ = protocol.unpack_id(word)
                node.frames_in += 1
                if self.model.offer(now, frame_id, dlc, record, node.key, extended):
                    self.arrival_gaps.add(frame_id, wall)
            del node.inbuf[:whole]
        if closed:
            self._drop(node)

    def _hand_over(self, now: float) -> None:
        deliveries = self.model.advance(now)
        if not deliveries:
            return
        # Epoch time of the start on the bus: now's wall clock less how long ago that start was.
        wall_now = time.time()
        for d in deliveries:
            wall = wall_now - (now - d.start_s)
            sent, _, word, dlc, data = protocol.RECORD.unpack(d.frame)
            record = protocol.RECORD.pack(sent, wall, word, dlc, data)
            self.queue_delay.add(d.queued_s)
            self.bus_gaps.add(word & protocol.ID_MASK, wall)
            for node in self._nodes.values():
                if node.key == d.source:
                    continue
                if len(node.outbuf) >= _RX_BUFFER_FRAMES * protocol.RECORD.size:
                    node.rx_overruns += 1
                    continue
                node.outbuf += record
                node.frames_out += 1

    def _write(self, node: _Node) -> None:
        try:
            n = node.sock.send(node.outbuf)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._drop(node)
            return
        del node.outbuf[:n]

    def summary(self) -> dict:
        """Bus load, drops, queueing delay, gaps per id, and the server's own stalls and CPU use."""
        return {"bus": self.model.summary(), "queue_delay": self.queue_delay.summary_ms(),
                "arrival_gaps": self.arrival_gaps.to_json(), "bus_gaps": self.bus_gaps.to_json(),
                "late_wakes": episodes_json(self.late_wakes),
                "nodes": [{"name": n.name, "frames_in": n.frames_in, "frames_out": n.frames_out,
                           "rx_overruns": n.rx_overruns} for n in [*self._gone, *self._nodes.values()]],
                "usage": self.usage.summary()}


def serve(server: EmbeddedServer, stats_out: str | Path | None = None) -> None:
    """Print the channel on one line (for a parent process to read), serve until stopped, write the stats."""
    print(server.channel, flush=True)
    try:
        server.serve_forever()
    finally:
        if stats_out is not None:
            write_json(stats_out, server.summary())
