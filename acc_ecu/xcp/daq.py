"""Dynamic DAQ: lists of ODTs of entries, configured by the master, sampled at the tick event.

One event channel (0, "tick"), raised once per ECU tick after the outputs are
sent and the measurement RAM is filled, so every list is consistent within a
tick. PIDs number ODTs absolutely over all lists (IDENTIFICATION_FIELD_TYPE_
ABSOLUTE); a list started with timestamps carries the ECU clock in µs (4 bytes)
after the PID of its first ODT. The configuration sequence is the standard one:
FREE_DAQ, ALLOC_DAQ, ALLOC_ODT, ALLOC_ODT_ENTRY, then SET_DAQ_PTR / WRITE_DAQ
and SET_DAQ_LIST_MODE; out of order it is ERR_SEQUENCE.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from a2l.layout import MAX_DAQ
from acc_ecu.xcp.protocol import MAX_DTO, Err, XcpError

MAX_ODTS = 48            # ODTs over all lists: 48 frames a tick is about 60 % of a 500 kbit/s bus at 10 ms
                         # (absolute ODT numbers could go to 0xFB; more would block the tick on the bus)
TIMESTAMP_SIZE = 4
MODE_TIMESTAMP = 0x10
MODE_PID_OFF = 0x20
MODE_DIRECTION_STIM = 0x02
MODE_SELECTED, MODE_RUNNING = 0x01, 0x40  # as GET_DAQ_LIST_MODE reports them (CURRENT_MODE)


@dataclass
class DaqList:
    odts: list[list[tuple[int, int]]] = field(default_factory=list)   # per ODT: (address, size) entries
    mode: int = 0
    event: int = 0
    prescaler: int = 1
    priority: int = 0
    selected: bool = False
    running: bool = False
    first_pid: int = 0
    _count: int = 0


class Daq:
    def __init__(self, readable):
        self._readable = readable   # (address, size) -> bytes; raises XcpError for memory that is not there
        self.free()

    def free(self) -> None:
        self.lists: list[DaqList] = []
        self.ptr: tuple[int, int, int] | None = None
        self._stage = "free"   # free -> daq -> odt -> entry

    @property
    def running(self) -> bool:
        return any(d.running for d in self.lists)

    def _not_running(self) -> None:
        if self.running:
            raise XcpError(Err.DAQ_ACTIVE, "DAQ is running")

    def _list(self, n: int) -> DaqList:
        if not 0 <= n < len(self.lists):
            raise XcpError(Err.OUT_OF_RANGE, f"no DAQ list {n}")
        return self.lists[n]

    def alloc_daq(self, count: int) -> None:
        self._not_running()
        if self._stage not in ("free", "daq"):
            raise XcpError(Err.SEQUENCE, "ALLOC_DAQ after ALLOC_ODT")
        if count > MAX_DAQ:
            raise XcpError(Err.MEMORY_OVERFLOW, f"at most {MAX_DAQ} DAQ lists")
        self.lists = [DaqList() for _ in range(count)]
        self._stage = "daq"

    def alloc_odt(self, n: int, count: int) -> None:
        self._not_running()
        if self._stage not in ("daq", "odt"):
            raise XcpError(Err.SEQUENCE, "ALLOC_ODT before ALLOC_DAQ or after ALLOC_ODT_ENTRY")
        d = self._list(n)
        if sum(len(x.odts) for x in self.lists) - len(d.odts) + count > MAX_ODTS:
            raise XcpError(Err.MEMORY_OVERFLOW, f"at most {MAX_ODTS} ODTs in all")
        d.odts = [[] for _ in range(count)]
        self.ptr = None
        pid = 0
        for x in self.lists:
            x.first_pid, pid = pid, pid + len(x.odts)
        self._stage = "odt"

    def alloc_odt_entry(self, n: int, odt: int, count: int) -> None:
        self._not_running()
        if self._stage not in ("odt", "entry"):
            raise XcpError(Err.SEQUENCE, "ALLOC_ODT_ENTRY before ALLOC_ODT")
        d = self._list(n)
        if not 0 <= odt < len(d.odts):
            raise XcpError(Err.OUT_OF_RANGE, f"no ODT {odt} in DAQ list {n}")
        if count > MAX_DTO - 1:
            raise XcpError(Err.MEMORY_OVERFLOW, f"at most {MAX_DTO - 1} entries per ODT")
        d.odts[odt] = [(0, 0)] * count
        self.ptr = None
        self._stage = "entry"

    def set_ptr(self, n: int, odt: int, entry: int) -> None:
        self._not_running()
        d = self._list(n)
        if not 0 <= odt < len(d.odts) or not 0 <= entry < len(d.odts[odt]):
            raise XcpError(Err.OUT_OF_RANGE, f"no entry {entry} in ODT {odt} of DAQ list {n}")
        self.ptr = (n, odt, entry)

    def write(self, bit_offset: int, size: int, ext: int, address: int) -> None:
        self._not_running()
        if self.ptr is None:
            raise XcpError(Err.SEQUENCE, "WRITE_DAQ without SET_DAQ_PTR")
        if bit_offset != 0xFF or ext != 0 or not 1 <= size <= MAX_DTO - 1:
            raise XcpError(Err.OUT_OF_RANGE, "entries are 1-7 whole bytes at address extension 0")
        self._readable(address, size)
        n, odt, entry = self.ptr
        d = self.lists[n]
        entries = d.odts[odt]
        room = _room(d, odt)
        if sum(s for _, s in entries) - entries[entry][1] + size > room:
            raise XcpError(Err.DAQ_CONFIG, f"ODT {odt} of DAQ list {n} holds {room} bytes")
        entries[entry] = (address, size)
        self.ptr = (n, odt, entry + 1) if entry + 1 < len(entries) else None

    def set_mode(self, mode: int, n: int, event: int, prescaler: int, priority: int) -> None:
        d = self._list(n)
        if d.running:
            raise XcpError(Err.DAQ_ACTIVE, f"DAQ list {n} is running")
        if event != 0:
            raise XcpError(Err.OUT_OF_RANGE, f"no event channel {event} (the ECU has one: 0, the tick)")
        if prescaler < 1 or mode & (MODE_PID_OFF | MODE_DIRECTION_STIM):
            raise XcpError(Err.MODE_NOT_VALID, "prescaler >= 1; no PID_OFF, no STIM")
        d.mode, d.event, d.prescaler, d.priority = mode, event, prescaler, priority

    def current_mode(self, n: int) -> bytes:
        """GET_DAQ_LIST_MODE's answer."""
        d = self._list(n)
        mode = (d.mode & MODE_TIMESTAMP) | (MODE_SELECTED if d.selected else 0) | (MODE_RUNNING if d.running else 0)
        return struct.pack("<BBHHBB", 0xFF, mode, 0, d.event, d.prescaler, d.priority)

    def start_stop(self, mode: int, n: int) -> int:
        d = self._list(n)
        if mode not in (0, 1, 2):
            raise XcpError(Err.MODE_NOT_VALID, f"START_STOP_DAQ_LIST mode {mode}")
        if mode in (1, 2):
            _check_fits(d, n)
        if mode == 0:
            d.running = d.selected = False
        elif mode == 1:
            d.running, d._count = True, 0
        else:
            d.selected = True
        return d.first_pid

    def synch(self, mode: int) -> None:
        if mode == 0:
            for d in self.lists:
                d.running = d.selected = False
        elif mode in (1, 2):
            if mode == 1:
                for n, d in enumerate(self.lists):
                    if d.selected:
                        _check_fits(d, n)
            for d in self.lists:
                if d.selected:
                    d.running, d.selected, d._count = mode == 1, False, 0
        else:
            raise XcpError(Err.MODE_NOT_VALID, f"START_STOP_SYNCH mode {mode}")

    def sample(self, timestamp_us: int) -> list[bytes]:
        """The DTOs of every running list due at this event (each already a whole frame's payload)."""
        out = []
        for d in self.lists:
            if not d.running:
                continue
            d._count += 1
            if d._count < d.prescaler:
                continue
            d._count = 0
            for i, entries in enumerate(d.odts):
                head = bytes([d.first_pid + i])
                if i == 0 and d.mode & MODE_TIMESTAMP:
                    head += struct.pack("<I", timestamp_us & 0xFFFF_FFFF)
                out.append(head + b"".join(self._readable(a, s) for a, s in entries if s))
        return out


def _room(d: DaqList, odt: int) -> int:
    """Payload bytes ODT ``odt`` of ``d`` holds: a frame less its PID, and the first less the timestamp."""
    return MAX_DTO - 1 - (TIMESTAMP_SIZE if odt == 0 and d.mode & MODE_TIMESTAMP else 0)


def _check_fits(d: DaqList, n: int) -> None:
    """A list is started only if it has ODTs and every DTO it will send fits a CAN frame (mode set last)."""
    if not d.odts:
        raise XcpError(Err.DAQ_CONFIG, f"DAQ list {n} has no ODT")
    for i, entries in enumerate(d.odts):
        if sum(s for _, s in entries) > _room(d, i):
            raise XcpError(Err.DAQ_CONFIG, f"ODT {i} of DAQ list {n} holds {_room(d, i)} bytes with this mode")
