"""The XCP slave's command processor: one CTO in, its response packets out (ASAM MCD-1 XCP 1.4, on CAN).

Pure protocol logic over :class:`~acc_ecu.xcp.memory.Memory` and
:class:`~acc_ecu.xcp.daq.Daq`: no bus, no clock of its own (the ECU's clock in
µs is passed in). Before CONNECT the slave is silent, as the standard wants;
after it, every command gets exactly one answer, except an UPLOAD longer than
one frame (slave block mode: several RES frames) and a DOWNLOAD block still
waiting for its DOWNLOAD_NEXT frames (master block mode: one answer at its end).
A command the slave does not implement is ERR_CMD_UNKNOWN, a frame too short for
its command ERR_CMD_SYNTAX; nothing a master sends raises.

Written by hand: no maintained Python XCP *slave* exists (pyxcp is a master;
the open slaves, XCPlite and XCPbasic, are C), and the slave must live inside the
ECU's tick loop.
"""

from __future__ import annotations

import os
import struct
import zlib
from typing import Callable

from a2l.access import KEY_LENGTH, SEED_LENGTH, key_for
from a2l.layout import CAL_BASE, CAL_SEGMENT, MAX_DAQ, REFERENCE_PAGE, event_cycle
from acc_ecu.xcp.daq import Daq
from acc_ecu.xcp.memory import Memory
from acc_ecu.xcp.protocol import (MAX_BS, MAX_CTO, MAX_DTO, MAX_UPLOAD_BLOCK, PID_ERR, PID_RES, PROTOCOL_VERSION,
                                  TRANSPORT_VERSION, Cmd, Err, Resource, XcpError, CHECKSUM_CRC_32)

PROTECTED = Resource.CAL_PAG | Resource.DAQ
DOWNLOAD_PAYLOAD = MAX_CTO - 2
COMM_MODE_BASIC = 0x80 | 0x40   # OPTIONAL (GET_COMM_MODE_INFO), SLAVE_BLOCK_MODE; Intel byte order, BYTE granularity
COMM_MODE_OPTIONAL = 0x01       # MASTER_BLOCK_MODE
DAQ_PROPERTIES = 0x01 | 0x02 | 0x10   # dynamic, prescaler, timestamps
TIMESTAMP_MODE = 0x34                 # 4 bytes, selectable per list, unit 1 µs
EVENT_PROPERTIES = 0x40 | 0x04        # consistency per DAQ list, DAQ direction
MAX_CHECKSUM_BLOCK = 0x10000


def _ok(*payload: int) -> bytes:
    return bytes((PID_RES, *payload))


class XcpSlave:
    def __init__(self, memory: Memory, secret: bytes, tick_s: float, clock_us: Callable[[], int],
                 random_bytes: Callable[[int], bytes] = os.urandom):
        self.memory, self._secret, self._clock_us, self._random = memory, secret, clock_us, random_bytes
        self.daq = Daq(memory.read)
        self._cycle, self._cycle_unit = event_cycle(tick_s)
        self.connected = False
        self._reset()
        self._handlers: dict[int, Callable[[bytes], list[bytes]]] = {
            Cmd.CONNECT: self._connect, Cmd.DISCONNECT: self._disconnect, Cmd.GET_STATUS: self._get_status,
            Cmd.SYNCH: lambda _d: [bytes((PID_ERR, Err.CMD_SYNCH))],
            Cmd.GET_COMM_MODE_INFO: lambda _d: [_ok(0, COMM_MODE_OPTIONAL, 0, MAX_BS, 0, 0, 0x10)],
            Cmd.GET_ID: self._get_id, Cmd.GET_SEED: self._get_seed, Cmd.UNLOCK: self._unlock,
            Cmd.SET_MTA: self._set_mta, Cmd.UPLOAD: self._upload, Cmd.SHORT_UPLOAD: self._short_upload,
            Cmd.BUILD_CHECKSUM: self._checksum, Cmd.DOWNLOAD: self._download, Cmd.DOWNLOAD_NEXT: self._download_next,
            Cmd.DOWNLOAD_MAX: self._download_max, Cmd.SET_CAL_PAGE: self._set_cal_page,
            Cmd.GET_CAL_PAGE: self._get_cal_page, Cmd.COPY_CAL_PAGE: self._copy_cal_page,
            Cmd.GET_PAG_PROCESSOR_INFO: lambda _d: [_ok(1, 0)], Cmd.GET_SEGMENT_INFO: self._segment_info,
            Cmd.GET_PAGE_INFO: self._page_info,
            Cmd.GET_DAQ_PROCESSOR_INFO: lambda _d: [struct.pack("<BBHHBB", PID_RES, DAQ_PROPERTIES, MAX_DAQ, 1, 0, 0)],
            Cmd.GET_DAQ_RESOLUTION_INFO: lambda _d: [struct.pack("<BBBBBBH", PID_RES, 1, MAX_DTO - 1, 1, 0,
                                                                 TIMESTAMP_MODE, 1)],
            Cmd.GET_DAQ_EVENT_INFO: self._event_info, Cmd.GET_DAQ_CLOCK: self._daq_clock,
            Cmd.FREE_DAQ: self._daq_cmd(lambda _a: self.daq.free(), ""),
            Cmd.ALLOC_DAQ: self._daq_cmd(lambda a: self.daq.alloc_daq(a[1]), "<BH"),
            Cmd.ALLOC_ODT: self._daq_cmd(lambda a: self.daq.alloc_odt(a[1], a[2]), "<BHB"),
            Cmd.ALLOC_ODT_ENTRY: self._daq_cmd(lambda a: self.daq.alloc_odt_entry(a[1], a[2], a[3]), "<BHBB"),
            Cmd.SET_DAQ_PTR: self._daq_cmd(lambda a: self.daq.set_ptr(a[1], a[2], a[3]), "<BHBB"),
            Cmd.WRITE_DAQ: self._daq_cmd(lambda a: self.daq.write(*a), "<BBBI"),
            Cmd.SET_DAQ_LIST_MODE: self._daq_cmd(lambda a: self.daq.set_mode(*a), "<BHHBB"),
            Cmd.GET_DAQ_LIST_MODE: lambda d: [self.daq.current_mode(_args(d, "<BH")[1])],
            Cmd.START_STOP_DAQ_LIST: self._start_stop_list,
            Cmd.START_STOP_SYNCH: self._daq_cmd(lambda a: self.daq.synch(a[0]), "<B"),
        }

    def _reset(self) -> None:
        self.locked = PROTECTED
        self.mta: int | None = None
        self._seed: tuple[int, bytes] | None = None
        self._block: tuple[int, bytearray] | None = None   # master block mode: (bytes still to come, data)
        self.daq.free()

    def handle(self, data: bytes) -> list[bytes]:
        """The answer packets to one command frame's payload (none: stay silent)."""
        if not data or (not self.connected and data[0] != Cmd.CONNECT):
            return []
        if self._block is not None and data[0] != Cmd.DOWNLOAD_NEXT:
            self._block = None   # a block cut short by another command is dropped, nothing written
        handler = self._handlers.get(data[0])
        if handler is None:
            return [bytes((PID_ERR, Err.CMD_UNKNOWN))]
        try:
            return handler(data)
        except XcpError as e:
            return [bytes((PID_ERR, e.code, *e.extra))]
        except Exception:  # a bug of ours must not stop the ECU: the master hears ERR_GENERIC
            self._block = None
            return [bytes((PID_ERR, Err.GENERIC))]

    def event(self) -> list[bytes]:
        """The tick's event: the DTOs of every running DAQ list."""
        return self.daq.sample(self._clock_us()) if self.connected else []

    # session, identification, access --------------------------------------------------------------------------

    def _connect(self, d: bytes) -> list[bytes]:
        mode, = _args(d, "<B")
        if mode not in (0, 1):
            raise XcpError(Err.OUT_OF_RANGE, f"CONNECT mode {mode}")
        if self.connected:   # another CONNECT (a second master): locked again, a running measurement goes on
            self.locked, self.mta, self._seed, self._block = PROTECTED, None, None, None
        else:
            self.connected = True
            self._reset()
        return [struct.pack("<BBBBHBB", PID_RES, PROTECTED, COMM_MODE_BASIC, MAX_CTO, MAX_DTO, PROTOCOL_VERSION,
                            TRANSPORT_VERSION)]

    def _disconnect(self, _d: bytes) -> list[bytes]:
        self._reset()
        self.connected = False
        return [_ok()]

    def _get_status(self, _d: bytes) -> list[bytes]:
        session = 0x40 if self.daq.running else 0
        return [struct.pack("<BBBBH", PID_RES, session, self.locked, 0, 0)]

    def _get_id(self, d: bytes) -> list[bytes]:
        kind, = _args(d, "<B")
        address, length = self.memory.id_text(kind)
        if length:
            self.mta = address
        return [struct.pack("<BBHI", PID_RES, 0, 0, length)]   # mode 0: the master uploads it from the MTA

    def _get_seed(self, d: bytes) -> list[bytes]:
        mode, resource = _args(d, "<BB")
        if mode == 1:   # the remaining part: the whole seed fitted the first answer
            if self._seed is None:
                raise XcpError(Err.SEQUENCE, "GET_SEED remaining part without a first part")
            return [_ok(0)]
        if mode != 0 or resource not in (Resource.CAL_PAG, Resource.DAQ, Resource.STIM, Resource.PGM):
            raise XcpError(Err.OUT_OF_RANGE, f"GET_SEED mode {mode} resource 0x{resource:02X}")
        if not self.locked & resource:
            self._seed = None
            return [_ok(0)]
        seed = bytes(self._random(SEED_LENGTH))
        self._seed = (resource, seed)
        return [_ok(len(seed), *seed)]

    def _unlock(self, d: bytes) -> list[bytes]:
        length, = _args(d, "<B")
        key = d[2:2 + min(length, MAX_CTO - 2)]
        if self._seed is None:
            raise XcpError(Err.SEQUENCE, "UNLOCK without GET_SEED")
        resource, seed = self._seed
        self._seed = None
        if length != KEY_LENGTH or len(key) != KEY_LENGTH or key != key_for(self._secret, resource, seed):
            self._reset()   # a wrong key ends the session, as the standard says
            self.connected = False
            raise XcpError(Err.ACCESS_LOCKED, "wrong key")
        self.locked &= ~resource
        return [_ok(self.locked)]

    def _require(self, resource: Resource) -> None:
        if self.locked & resource:
            raise XcpError(Err.ACCESS_LOCKED, f"{resource.name} is locked: GET_SEED and UNLOCK first")

    # memory ------------------------------------------------------------------------------------------------------

    def _set_mta(self, d: bytes) -> list[bytes]:
        _r, ext, address = _args(d, "<HBI")
        if ext != 0:
            raise XcpError(Err.OUT_OF_RANGE, f"address extension {ext}")
        self.mta = address
        return [_ok()]

    def _take_mta(self, n: int) -> int:
        if self.mta is None:
            raise XcpError(Err.SEQUENCE, "no MTA: SET_MTA first")
        address, self.mta = self.mta, self.mta + n
        return address

    def _upload(self, d: bytes) -> list[bytes]:
        n, = _args(d, "<B")
        if not 1 <= n <= MAX_UPLOAD_BLOCK:
            raise XcpError(Err.OUT_OF_RANGE, f"UPLOAD of {n} bytes")
        if self.mta is None:
            raise XcpError(Err.SEQUENCE, "no MTA: SET_MTA first")
        data = self.memory.read(self.mta, n)
        self.mta += n
        step = MAX_CTO - 1
        return [bytes((PID_RES,)) + data[i:i + step] for i in range(0, n, step)]

    def _short_upload(self, d: bytes) -> list[bytes]:
        n, _r, ext, address = _args(d, "<BBBI")
        if not 1 <= n <= MAX_CTO - 1 or ext != 0:
            raise XcpError(Err.OUT_OF_RANGE, f"SHORT_UPLOAD of {n} bytes at extension {ext}")
        data = self.memory.read(address, n)
        self.mta = address + n
        return [bytes((PID_RES,)) + data]

    def _checksum(self, d: bytes) -> list[bytes]:
        _r1, _r2, n = _args(d, "<BHI")
        if not 1 <= n <= MAX_CHECKSUM_BLOCK:
            raise XcpError(Err.OUT_OF_RANGE, f"BUILD_CHECKSUM of {n} bytes (at most {MAX_CHECKSUM_BLOCK})")
        if self.mta is None:
            raise XcpError(Err.SEQUENCE, "no MTA: SET_MTA first")
        crc = zlib.crc32(self.memory.read(self.mta, n))
        self.mta += n
        return [struct.pack("<BBHI", PID_RES, CHECKSUM_CRC_32, 0, crc)]

    def _write(self, data: bytes) -> list[bytes]:
        self._require(Resource.CAL_PAG)
        address = self._take_mta(0)
        self.memory.write(address, data)
        self.mta = address + len(data)
        return [_ok()]

    def _download(self, d: bytes) -> list[bytes]:
        n, = _args(d, "<B")
        self._require(Resource.CAL_PAG)
        if not 1 <= n <= MAX_BS * DOWNLOAD_PAYLOAD:
            raise XcpError(Err.OUT_OF_RANGE, f"DOWNLOAD of {n} bytes")
        chunk = d[2:2 + min(n, DOWNLOAD_PAYLOAD)]
        if len(chunk) < min(n, DOWNLOAD_PAYLOAD):
            raise XcpError(Err.CMD_SYNTAX, "DOWNLOAD frame shorter than its data")
        if n <= DOWNLOAD_PAYLOAD:
            return self._write(chunk)
        self._take_mta(0)
        self._block = (n - len(chunk), bytearray(chunk))
        return []   # master block mode: the answer comes with the last DOWNLOAD_NEXT

    def _download_next(self, d: bytes) -> list[bytes]:
        n, = _args(d, "<B")
        if self._block is None:
            raise XcpError(Err.SEQUENCE, "DOWNLOAD_NEXT without a DOWNLOAD block")
        left, data = self._block
        if n != left:
            self._block = None
            raise XcpError(Err.SEQUENCE, f"DOWNLOAD_NEXT says {n} bytes left, {left} are", extra=(left,))
        chunk = d[2:2 + min(n, DOWNLOAD_PAYLOAD)]
        data += chunk
        if len(chunk) < min(n, DOWNLOAD_PAYLOAD):
            self._block = None
            raise XcpError(Err.CMD_SYNTAX, "DOWNLOAD_NEXT frame shorter than its data")
        if n > DOWNLOAD_PAYLOAD:
            self._block = (n - len(chunk), data)
            return []
        self._block = None
        return self._write(bytes(data))

    def _download_max(self, d: bytes) -> list[bytes]:
        if len(d) < MAX_CTO:
            raise XcpError(Err.CMD_SYNTAX, "DOWNLOAD_MAX carries 7 bytes")
        return self._write(d[1:MAX_CTO])

    # pages -------------------------------------------------------------------------------------------------------

    def _set_cal_page(self, d: bytes) -> list[bytes]:
        mode, segment, page = _args(d, "<BBB")
        self._require(Resource.CAL_PAG)
        if not mode & 0x03 or mode & ~0x83:
            raise XcpError(Err.MODE_NOT_VALID, f"SET_CAL_PAGE mode 0x{mode:02X}")
        if segment != CAL_SEGMENT and not mode & 0x80:
            raise XcpError(Err.SEGMENT_NOT_VALID, f"segment {segment}")
        self.memory.set_page(ecu=bool(mode & 0x01), xcp=bool(mode & 0x02), page=page)
        return [_ok()]

    def _get_cal_page(self, d: bytes) -> list[bytes]:
        mode, segment = _args(d, "<BB")
        if mode not in (0x01, 0x02):
            raise XcpError(Err.MODE_NOT_VALID, f"GET_CAL_PAGE mode 0x{mode:02X}")
        if segment != CAL_SEGMENT:
            raise XcpError(Err.SEGMENT_NOT_VALID, f"segment {segment}")
        return [_ok(0, 0, self.memory.ecu_page if mode == 0x01 else self.memory.xcp_page)]

    def _copy_cal_page(self, d: bytes) -> list[bytes]:
        src_seg, src, dst_seg, dst = _args(d, "<BBBB")
        self._require(Resource.CAL_PAG)
        if src_seg != CAL_SEGMENT or dst_seg != CAL_SEGMENT:
            raise XcpError(Err.SEGMENT_NOT_VALID, f"segments {src_seg} -> {dst_seg}")
        self.memory.copy_page(src, dst)
        return [_ok()]

    def _segment_info(self, d: bytes) -> list[bytes]:
        mode, segment, info, _mapping = _args(d, "<BBBB")
        if segment != CAL_SEGMENT:
            raise XcpError(Err.SEGMENT_NOT_VALID, f"segment {segment}")
        if mode == 0 and info in (0, 1):
            return [struct.pack("<BBHI", PID_RES, 0, 0, CAL_BASE if info == 0 else self.memory.layout.cal_size)]
        if mode == 1:   # 2 pages, extension 0, no mapping, no compression or encryption
            return [_ok(2, 0, 0, 0, 0)]
        raise XcpError(Err.OUT_OF_RANGE, f"GET_SEGMENT_INFO mode {mode} info {info}")

    def _page_info(self, d: bytes) -> list[bytes]:
        _r, segment, page = _args(d, "<BBB")
        if segment != CAL_SEGMENT:
            raise XcpError(Err.SEGMENT_NOT_VALID, f"segment {segment}")
        if page not in (0, 1):
            raise XcpError(Err.PAGE_NOT_VALID, f"page {page}")
        return [_ok(0x0F if page == REFERENCE_PAGE else 0x3F, CAL_SEGMENT)]  # the reference page: no XCP write

    # DAQ ---------------------------------------------------------------------------------------------------------

    def _daq_cmd(self, action: Callable[[tuple], None], fmt: str) -> Callable[[bytes], list[bytes]]:
        def run(d: bytes) -> list[bytes]:
            args = _args(d, fmt) if fmt else ()
            self._require(Resource.DAQ)
            action(args)
            return [_ok()]
        return run

    def _start_stop_list(self, d: bytes) -> list[bytes]:
        mode, n = _args(d, "<BH")
        self._require(Resource.DAQ)
        return [_ok(self.daq.start_stop(mode, n))]

    def _event_info(self, d: bytes) -> list[bytes]:
        _r, channel = _args(d, "<BH")
        if channel != 0:
            raise XcpError(Err.OUT_OF_RANGE, f"no event channel {channel}")
        self.mta, length = self.memory.event_name()
        return [_ok(EVENT_PROPERTIES, MAX_DAQ, length, self._cycle, self._cycle_unit, 0)]

    def _daq_clock(self, _d: bytes) -> list[bytes]:
        return [struct.pack("<BBBBI", PID_RES, 0, 0, 0, self._clock_us() & 0xFFFF_FFFF)]


def _args(d: bytes, fmt: str) -> tuple:
    """The command's parameters after its code, or ERR_CMD_SYNTAX for a frame too short to hold them."""
    try:
        return struct.unpack_from(fmt, d, 1)
    except struct.error:
        raise XcpError(Err.CMD_SYNTAX, "frame too short for its command") from None
