"""The slave's memory: the calibration segment's two pages, measurement RAM, the EPK and the id texts.

The working page (0, RAM) is what calibration writes change; the reference page
(1, flash) holds the calibration the ECU started with and cannot be written.
The ECU runs on one page and XCP accesses one page, each chosen by SET_CAL_PAGE.

A write is checked before anything changes: each characteristic it touches must
hold a value in its declared range, and the parameter set must pass the same
cross-field checks a TOML file does; otherwise ERR_OUT_OF_RANGE and the page is
as it was. Writing the page the ECU runs on bumps :attr:`Memory.version`; the ECU
takes the new parameter set at its next tick boundary (:mod:`acc_ecu.xcp.port`),
never half-way through a tick.
"""

from __future__ import annotations

from a2l.layout import (A2L_NAME, CAL_BASE, EPK_ADDRESS, EPK_LENGTH, ID_TEXT, MEAS_BASE, REFERENCE_PAGE,
                        WORKING_PAGE, Layout, check_params)
from acc_ecu.params import EcuParams
from acc_ecu.xcp.protocol import Err, XcpError
from hilbase.errors import UserError

ID_BASE = 0x0000_1100   # GET_ID texts: type n at ID_BASE + 0x40 n
ID_STRIDE = 0x40
EVENT_NAME_ADDRESS = 0x0000_1400
EVENT_NAME = b"tick"


class Memory:
    def __init__(self, layout: Layout, params: EcuParams):
        self.layout, self.base = layout, params
        self._base_page = layout.page_of(params)
        self.pages = [bytearray(self._base_page), bytearray(self._base_page)]
        self.ecu_page = self.xcp_page = WORKING_PAGE
        self.meas = bytearray(layout.meas_size)
        self.version = 0   # bumps whenever what the ECU runs on changes
        self._ids = {0: ID_TEXT.encode(), 1: A2L_NAME.encode()}
        self._rom = {EPK_ADDRESS: layout.epk.encode().ljust(EPK_LENGTH, b"\0"),
                     **{ID_BASE + ID_STRIDE * t: text for t, text in self._ids.items()},
                     EVENT_NAME_ADDRESS: EVENT_NAME}

    def id_text(self, kind: int) -> tuple[int, int]:
        """(address, length) of GET_ID's text of this kind; length 0 if the ECU has none."""
        text = self._ids.get(kind)
        return (ID_BASE + ID_STRIDE * kind, len(text)) if text else (0, 0)

    @staticmethod
    def event_name() -> tuple[int, int]:
        """(address, length) of the event channel's name, which GET_DAQ_EVENT_INFO points the MTA at."""
        return EVENT_NAME_ADDRESS, len(EVENT_NAME)

    def _region(self, address: int, n: int) -> tuple[bytearray | bytes, int]:
        """(buffer, offset) that holds [address, address + n), or ACCESS_DENIED."""
        if CAL_BASE <= address and address + n <= CAL_BASE + self.layout.cal_size:
            return self.pages[self.xcp_page], address - CAL_BASE
        if MEAS_BASE <= address and address + n <= MEAS_BASE + self.layout.meas_size:
            return self.meas, address - MEAS_BASE
        for start, data in self._rom.items():
            if start <= address and address + n <= start + len(data):
                return data, address - start
        raise XcpError(Err.ACCESS_DENIED, f"no memory at 0x{address:08X}+{n}")

    def read(self, address: int, n: int) -> bytes:
        buf, off = self._region(address, n)
        return bytes(buf[off:off + n])

    def write(self, address: int, data: bytes) -> None:
        """Write calibration data to the page XCP accesses, if every value stays valid."""
        buf, off = self._region(address, len(data))
        if buf is not self.pages[self.xcp_page]:
            raise XcpError(Err.ACCESS_DENIED, "only the calibration segment can be written")
        if self.xcp_page == REFERENCE_PAGE:
            raise XcpError(Err.WRITE_PROTECTED, "the reference page is read-only")
        page = bytearray(buf)
        page[off:off + len(data)] = data
        self.params_of(page)  # raises OUT_OF_RANGE: nothing written
        buf[off:off + len(data)] = data
        if self.xcp_page == self.ecu_page:
            self.version += 1

    def params_of(self, page: bytes | bytearray) -> EcuParams:
        """The parameter set a page holds: the start-up set with every characteristic whose bytes differ from it
        replaced (the rest keep their exact values), checked as a TOML file is."""
        changed = {c.name for c in self.layout.characteristics
                   if page[c.address - CAL_BASE:c.address - CAL_BASE + c.size]
                   != self._base_page[c.address - CAL_BASE:c.address - CAL_BASE + c.size]}
        try:
            params = self.layout.params_of(page, self.base, only=changed)
            check_params(params)
        except (ValueError, UserError) as e:
            raise XcpError(Err.OUT_OF_RANGE, str(e)) from None
        return params

    def ecu_params(self) -> EcuParams:
        return self.params_of(self.pages[self.ecu_page])

    def set_page(self, ecu: bool, xcp: bool, page: int) -> None:
        if page not in (WORKING_PAGE, REFERENCE_PAGE):
            raise XcpError(Err.PAGE_NOT_VALID, f"page {page}")
        if ecu and page != self.ecu_page:
            self.ecu_page = page
            self.version += 1
        if xcp:
            self.xcp_page = page

    def copy_page(self, src: int, dst: int) -> None:
        if src not in (WORKING_PAGE, REFERENCE_PAGE) or dst not in (WORKING_PAGE, REFERENCE_PAGE):
            raise XcpError(Err.PAGE_NOT_VALID, f"page {src} -> {dst}")
        if dst == REFERENCE_PAGE:
            raise XcpError(Err.WRITE_PROTECTED, "the reference page is read-only")
        self.pages[dst][:] = self.pages[src]
        if dst == self.ecu_page:
            self.version += 1
