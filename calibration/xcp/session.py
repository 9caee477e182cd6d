"""A master session with the running ECU over XCP on CAN, through pyxcp.

pyxcp speaks the protocol; this module gives it the bus the rest of the CLI
opens (``-i/-c/-b``), the seed & key function of :mod:`a2l.access`, and the
ECU's description (:mod:`a2l.layout`), so that users name values as ``acc-hil
params`` prints them. On connecting, the ECU's EPK is compared with the
layout's: a master whose A2L is not the ECU's stops there. Every refusal or
silence becomes one :class:`~hilbase.errors.UserError` line saying what to do.
"""

from __future__ import annotations

import dataclasses
import logging
import struct
from typing import Any

import can

from a2l.access import CMD_ID, RES_ID, key_for, secret
from a2l.layout import CAL_BASE, EPK_ADDRESS, EPK_LENGTH, LAYOUT, Characteristic, Item, Layout
from acc_ecu.params import EcuParams
from dbc.bus import BusSpec, open_bus
from hilbase.errors import Lost, UserError

PAGES = {"working": 0, "reference": 1}
WRONG_KEY = ("the ECU refused the key: the master's XCP secret is not the ECU's "
             "(ACC_HIL_XCP_SECRET or --xcp-secret-file on both sides)")
_WHY = {  # XCP error -> what it means for a user of this ECU
    "ERR_ACCESS_LOCKED": "the ECU is locked again: another master connected to it (one master at a time)",
    "ERR_WRITE_PROTECTED": "the page XCP accesses is the reference page, which is read-only "
                           "('acc-hil xcp page working' first)",
    "ERR_ACCESS_DENIED": "no such memory in the ECU",
}


def _quiet_pyxcp() -> None:
    """pyxcp logs every refused command with rich tables; the session reports refusals itself."""
    for name in ("pyxcp", "pyxcp.master", "pyxcp.transport"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


def _code(e: Exception) -> str:
    code = e.args[0] if e.args else ""
    return str(getattr(code, "name", code))


class XcpSession:
    """Connected and unlocked (CAL/PAG, DAQ) inside ``with``; ``policy``: a pyxcp DAQ policy, for measuring;
    ``unlock=False``: left locked (``master`` is pyxcp's, for a caller that drives it itself)."""

    def __init__(self, spec: BusSpec, *, cmd_id: int = CMD_ID, res_id: int = RES_ID, secret_file: str | None = None,
                 timeout_s: float = 1.0, layout: Layout = LAYOUT, policy: Any = None, unlock: bool = True):
        self.spec, self.cmd_id, self.res_id, self.timeout_s = spec, cmd_id, res_id, timeout_s
        self.layout, self.policy, self._secret_file, self._unlock = layout, policy, secret_file, unlock
        self._secret: bytes | None = None   # read once the ECU answers: an absent ECU is the one thing to say
        self.bus: can.BusABC | None = None
        self.master = None

    def __enter__(self) -> XcpSession:
        from pyxcp.config import create_application_from_config, set_application
        from pyxcp.master import Master
        from pyxcp.types import XcpTimeoutError

        _quiet_pyxcp()
        self.bus = open_bus(self.spec)
        app = create_application_from_config(
            {"Transport": {"CAN": {"interface": "custom", "can_id_master": self.cmd_id, "can_id_slave": self.res_id}},
             "General": {"seed_n_key_function": lambda res, seed: key_for(self._secret, res, seed),
                         "connect_retries": 0, "disable_error_handling": True, "diagnostics_on_failure": False}},
            log_level=logging.CRITICAL)
        app.transport.layer, app.transport.timeout = "CAN", self.timeout_s
        set_application(app)  # pyxcp's DAQ policies look the application up
        try:
            self.master = Master("can", config=app, policy=self.policy, transport_layer_interface=self.bus)
            self.master.transport.connect()
            self.master.connect()
        except XcpTimeoutError:
            self.close()
            raise UserError(f"no ECU answers XCP (commands 0x{self.cmd_id:X}, responses 0x{self.res_id:X}) on "
                            f"{self.spec.describe()} within {self.timeout_s:g} s: is the ECU running on this bus "
                            f"(acc-hil run prints it), with the same --xcp-cmd-id/--xcp-res-id?") from None
        except BaseException:
            self.close()
            raise
        try:
            epk = self._call(self.master.shortUpload, 7, EPK_ADDRESS)
            epk += self._fetch(EPK_ADDRESS + 7, EPK_LENGTH - 7)
            epk = epk.rstrip(b"\0").decode(errors="replace")
            if epk != self.layout.epk:
                raise UserError(f"the ECU's EPK is '{epk}', this tool's A2L is '{self.layout.epk}': the ECU runs "
                                f"another build; use the acc-hil it came with")
            self._secret = secret(self._secret_file, who="xcp master")
            if self._unlock:
                self._call(self.master.cond_unlock, "calpag,daq", why={"ERR_ACCESS_LOCKED": WRONG_KEY})
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        if self.master is not None:
            try:
                self.master.disconnect()
            except Exception:  # the ECU may be gone already: nothing left to tell it
                pass
        self.close()

    def close(self) -> None:
        if self.master is not None:
            try:
                self.master.close()
            except Exception:  # closing a transport whose bus went away
                pass
            self.master = None
        if self.bus is not None:
            self.bus.shutdown()
            self.bus = None

    def _call(self, fn, *args, what: str = "", why: dict[str, str] | None = None):
        """One pyxcp call; its timeouts, XCP errors (explained by ``why``, else the usual meaning) and a lost bus
        as UserErrors."""
        from pyxcp.types import XcpResponseError, XcpTimeoutError
        try:
            return fn(*args)
        except XcpTimeoutError:
            raise Lost(f"the ECU stopped answering XCP on {self.spec.describe()}") from None
        except can.CanError as e:
            raise Lost(f"lost the bus ({self.spec.describe()}): {e}") from None
        except XcpResponseError as e:
            code = _code(e)
            meaning = (why or {}).get(code) or _WHY.get(code, code)
            raise UserError(f"{what + ': ' if what else ''}{meaning}") from None

    def _fetch(self, address: int, n: int) -> bytes:
        self._call(self.master.setMta, address)
        return self._call(self.master.fetch, n)

    # values ----------------------------------------------------------------------------------------------------

    def read(self, names: list[str]) -> dict[str, Any]:
        """Each name's value: a parameter as it stands on the page XCP accesses (the one the ECU runs on, unless
        SET_CAL_PAGE set the two apart), a measurement as measured after the last tick."""
        out = {}
        for name in names:
            item = self.item(name)
            data = self._call(self.master.shortUpload, item.size, item.address, what=name)
            out[name] = value_of(item, data)
        return out

    def item(self, name: str) -> Item:
        return self.layout.item(name)

    def write(self, name: str, value: Any) -> Any:
        """Write one parameter into the page XCP accesses; the value the ECU holds after it."""
        c = self.layout.characteristic(name)
        try:
            data = c.encode(parse_value(c, value))
        except (OverflowError, struct.error):
            raise UserError(f"{name} = {value} does not fit its {c.datatype}; the declared range is "
                            f"[{c.lo}, {c.hi}]") from None
        try:
            self._call(self.master.setMta, c.address, what=name)
            self._call(self.master.download, data, what=name)
        except UserError as e:
            if "ERR_OUT_OF_RANGE" not in str(e):
                raise
            try:
                c.value(data)
            except ValueError:
                unit = "" if c.unit in ("", "-") else f" {c.unit}"
                raise UserError(f"the ECU refused {name} = {value}: out of range [{c.lo}, {c.hi}]{unit}") from None
            raise UserError(f"the ECU refused {name} = {value}: it contradicts another parameter "
                            f"(the same check as for a TOML file; see 'acc-hil params --help')") from None
        return self.read([name])[name]

    def page_bytes(self) -> bytes:
        return self._fetch(CAL_BASE, self.layout.cal_size)

    def params(self) -> EcuParams:
        """The parameter set on the page XCP accesses."""
        page = self.page_bytes()
        try:
            p = self.layout.params_of(page, EcuParams())
        except ValueError as e:
            raise UserError(f"the ECU's page holds an invalid value: {e}") from None
        return dataclasses.replace(p, source=f"downloaded over XCP from the ECU (EPK {self.layout.epk})")

    def upload(self, params: EcuParams) -> list[tuple[str, Any, Any]]:
        """Write every parameter of ``params`` that differs from the page; (name, was, now) for each. The order
        follows the declarations, and a write that only an earlier one blocked is retried after the others."""
        page, target = self.page_bytes(), self.layout.page_of(params)
        pending = [c for c in self.layout.characteristics if _bytes(page, c) != _bytes(target, c)]
        changes, last_error = [], None
        while pending:
            left = []
            for c in pending:
                try:
                    was = value_of(c, _bytes(page, c))
                    changes.append((c.name, was, self.write(c.name, c.value(_bytes(target, c)))))
                except UserError as e:
                    left.append(c)
                    last_error = e
            if len(left) == len(pending):
                raise UserError(f"{len(changes)} parameters written, {len(left)} refused, e.g. {last_error}")
            pending = left
        return changes

    def page(self, name: str | None = None) -> str:
        """Switch the ECU and XCP to that page (``None``: only ask); the page the ECU runs on."""
        if name is not None:
            self._call(self.master.setCalPage, 0x83, 0, PAGES[name], what="page")
        page = self._call(self.master.getCalPage, 0x01, 0, what="page")
        return {v: k for k, v in PAGES.items()}[page]

    def restore(self) -> None:
        """Copy the reference page onto the working page: the calibration the ECU started with."""
        self._call(self.master.copyCalPage, 0, PAGES["reference"], 0, PAGES["working"], what="copy")


def _bytes(page: bytes | bytearray, c: Characteristic) -> bytes:
    off = c.address - CAL_BASE
    return bytes(page[off:off + c.size])


def value_of(item: Item, data: bytes) -> Any:
    """A value read from the ECU: a parameter as the ECU uses it, a measurement as a number or its choice name."""
    if isinstance(item, Characteristic):
        try:
            return item.value(data)
        except ValueError:
            return item.physical(data)
    v = item.physical(data)
    return item.choices[v] if item.choices and 0 <= v < len(item.choices) else v


def parse_value(c: Characteristic, value: Any) -> Any:
    """A value given on the command line (text) or in code, as the characteristic's type; UserError if it is not."""
    if not isinstance(value, str):
        return value
    text = value.strip()
    if c.pytype is bool:
        if text.lower() in ("true", "1", "on", "yes"):
            return True
        if text.lower() in ("false", "0", "off", "no"):
            return False
        raise UserError(f"{c.name} is true or false, not '{value}'")
    if c.choices:
        if text not in c.choices:
            raise UserError(f"{c.name} = '{value}' is unknown; use one of: {', '.join(c.choices)}")
        return text
    try:
        return int(text, 0) if c.pytype is int else float(text)
    except ValueError:
        kind = "an integer" if c.pytype is int else "a number"
        raise UserError(f"{c.name} must be {kind}, not '{value}'") from None
