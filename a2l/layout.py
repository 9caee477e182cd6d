"""The memory image: every calibration parameter and measurement variable at a fixed address.

Generated from the declarations, so it cannot drift from ``acc-hil params``:
each numeric, boolean or choice field of :class:`acc_ecu.params.EcuParams`
becomes a *characteristic*, named as ``acc-hil params`` prints it
(``switching.t_safety``), laid out in declaration order in the calibration
segment; the :data:`MEASUREMENTS` below go into measurement RAM. Addresses change
only when the declarations do, and the EPK (a hash of the layout, at
:data:`EPK_ADDRESS` and in the A2L) lets a master see that its A2L is the ECU's.

Storage types, little-endian (Intel) as the ECU's XCP answers CONNECT:

- a number is FLOAT32_IEEE: one value fits one DOWNLOAD on classic CAN (6 data
  bytes), as on production ECUs. Read back, a float32 is taken as the shortest
  decimal that float32 holds (:func:`f32_value`), so 1.12 written is 1.12, not
  1.1200000047683716, and a value within float32 rounding of a declared limit is
  held at that limit;
- an integer is SLONG; a boolean UBYTE 0/1; a choice (``controller``) UBYTE,
  the index into its choices. Free text (``source``) is not calibration data and
  has no address.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import struct
import typing
from dataclasses import dataclass
from typing import Any

import numpy as np

from acc_ecu.params import EcuParams
from acc_ecu.signals import FaultReason, FaultSource, Mode
from acc_ecu.upper import REGISTRY
from hilbase.errors import UserError

EPK_ADDRESS = 0x0000_1000
EPK_LENGTH = 32
CAL_BASE = 0x0001_0000    # segment 0: working page (0, RAM) and reference page (1, flash)
MEAS_BASE = 0x0002_0000   # measurement RAM
CAL_SEGMENT, WORKING_PAGE, REFERENCE_PAGE = 0, 0, 1
MAX_DAQ = 4                   # DAQ lists the ECU's slave can allocate
ID_TEXT = "acc-hil ACC ECU"   # GET_ID type 0
A2L_NAME = "acc_ecu"          # GET_ID type 1: the ASAM-MC2 file name without path and extension

# struct code, A2L datatype, size
_TYPES = {"f32": ("<f", "FLOAT32_IEEE", 4), "i32": ("<i", "SLONG", 4), "u32": ("<I", "ULONG", 4),
          "u8": ("<B", "UBYTE", 1)}


def event_cycle(tick_s: float) -> tuple[int, int]:
    """(TIME_CYCLE, TIME_UNIT) of a DAQ event every ``tick_s``: in ms if whole ms fit a byte, else the coarsest
    finer unit, else a coarser one. TIME_UNIT n is 10^n ns."""
    for unit in (6, 5, 4, 3, 2, 1, 0, 7, 8, 9):
        cycle = tick_s * 10 ** (9 - unit)
        if 1 <= round(cycle) <= 255 and math.isclose(cycle, round(cycle), rel_tol=1e-9):
            return round(cycle), unit
    raise ValueError(f"a tick of {tick_s} s is no whole number (1-255) of an XCP time unit")


def f32_value(x: float) -> float:
    """The shortest decimal float32 holds for ``x``, as a Python float (what a FLOAT32 value means)."""
    return float(np.format_float_positional(np.float32(x), unique=True, trim="0"))


@dataclass(frozen=True, kw_only=True)
class Item:
    """One named value in the image: where it is, how it is stored, what it means."""

    name: str
    address: int
    kind: str                    # a key of _TYPES
    unit: str = ""
    doc: str = ""
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] = ()   # a UBYTE that names one of these (an enum); booleans: ("false", "true")

    @property
    def size(self) -> int:
        return _TYPES[self.kind][2]

    @property
    def datatype(self) -> str:
        return _TYPES[self.kind][1]

    def limits(self) -> tuple[float, float]:
        """The declared range, or the type's, as the A2L's LIMITS give it: for a float32, the limits as float32
        holds them (a value stored at a limit is then within the A2L's LIMITS, as the ECU takes it)."""
        if self.choices:
            return 0.0, float(len(self.choices) - 1)
        full = {"f32": (-3.4e38, 3.4e38), "i32": (-2.0**31, 2.0**31 - 1), "u32": (0.0, 2.0**32 - 1),
                "u8": (0.0, 255.0)}[self.kind]
        lo, hi = (full[0] if self.lo is None else float(self.lo)), (full[1] if self.hi is None else float(self.hi))
        return (float(np.float32(lo)), float(np.float32(hi))) if self.kind == "f32" else (lo, hi)

    def encode(self, value: Any) -> bytes:
        if self.choices:
            value = self.choices.index(value) if isinstance(value, str) else int(value)
        return struct.pack(_TYPES[self.kind][0], value)

    def raw(self, data: bytes | bytearray | memoryview) -> float | int:
        """The stored number (a choice's index, a boolean's 0/1)."""
        return struct.unpack(_TYPES[self.kind][0], bytes(data))[0]

    def physical(self, data: bytes | bytearray | memoryview) -> float | int:
        """The value as a number for measuring: a float32 as its shortest decimal."""
        v = self.raw(data)
        return f32_value(v) if self.kind == "f32" and math.isfinite(v) else v


@dataclass(frozen=True, kw_only=True)
class Characteristic(Item):
    """A calibration parameter: ``key`` its field path in :class:`EcuParams` (table, field)."""

    key: tuple[str, ...]
    pytype: type = float

    def value(self, data: bytes | bytearray | memoryview) -> Any:
        """The parameter as the ECU uses it, or ValueError if the bytes hold no valid value."""
        v = self.raw(data)
        if self.choices and self.pytype is str:
            if not 0 <= v < len(self.choices):
                raise ValueError(f"{v} is not one of the {len(self.choices)} choices")
            return self.choices[v]
        if self.pytype is bool:
            if v not in (0, 1):
                raise ValueError(f"{v} is not 0 or 1")
            return bool(v)
        if self.pytype is int:
            return self._in_range(v, v)
        if not math.isfinite(v):
            raise ValueError(f"{v} is not finite")
        return self._in_range(v, f32_value(v))

    def _in_range(self, stored: float, v: float) -> float | int:
        lo, hi = self.lo, self.hi
        if self.kind == "f32":  # the limits as float32 holds them: a default at a limit stays in range
            lo = None if lo is None else float(np.float32(lo))
            hi = None if hi is None else float(np.float32(hi))
        if (lo is not None and stored < lo) or (hi is not None and stored > hi):
            raise ValueError(f"{v} is out of range [{self.lo}, {self.hi}] {self.unit}".rstrip())
        if self.pytype is float:
            v = min(self.hi, v) if self.hi is not None else v
            v = max(self.lo, v) if self.lo is not None else v
        return v


@dataclass(frozen=True, kw_only=True)
class Measurement(Item):
    pass


# What an engineer measures while calibrating; the ECU fills these after every tick (acc_ecu.xcp.probe).
# (name, kind, unit, doc, choices)
_MEASURED: tuple[tuple[str, str, str, str, tuple[str, ...]], ...] = (
    ("tick", "u32", "-", "ticks the ECU has run", ()),
    ("mode", "u8", "", "ACC mode (ACC_STATUS.Mode)", tuple(m.name for m in Mode)),
    ("target_detected", "u8", "", "a target is selected", ("false", "true")),
    ("target_id", "i32", "-", "object id of the selected target, -1 for none", ()),
    ("speed_mps", "f32", "m/s", "ego speed, from VEHICLE_STATE", ()),
    ("accel_mps2", "f32", "m/s^2", "measured longitudinal acceleration", ()),
    ("set_speed_mps", "f32", "m/s", "the driver's set speed", ()),
    ("time_gap_s", "f32", "s", "time gap in use", ()),
    ("gap_m", "f32", "m", "distance to the target (0 without one)", ()),
    ("desired_gap_m", "f32", "m", "d_desire = time gap * speed + d0", ()),
    ("l_desire_m", "f32", "m", "L_desire = t_safety * d_desire: distance control hands back beyond it", ()),
    ("d_err_m", "f32", "m", "distance error d_desire - gap (0 without a target)", ()),
    ("v_rel_mps", "f32", "m/s", "relative speed, lead minus ego (0 without a target)", ()),
    ("a_des_mps2", "f32", "m/s^2", "desired acceleration after the envelope and jerk limit", ()),
    ("accel_request_mps2", "f32", "m/s^2", "acceleration request as sent on ACC_STATUS", ()),
    ("throttle_v", "f32", "V", "throttle voltage sent", ()),
    ("throttle_active", "u8", "", "throttle request active", ("false", "true")),
    ("brake_bar", "f32", "bar", "brake pressure sent", ()),
    ("brake_active", "u8", "", "brake request active", ("false", "true")),
    ("fuzzy_kp", "f32", "%/(m/s^2)", "proportional gain the fuzzy scheduler chose this tick", ()),
    ("fuzzy_ki", "f32", "%/(m/s^2)/s", "integral gain the fuzzy scheduler chose this tick", ()),
    ("fcw", "u8", "", "forward collision warning", ("false", "true")),
    ("aeb", "u8", "", "emergency braking", ("false", "true")),
    ("fault_reason", "u8", "", "ACC_STATUS.FaultReason", tuple(r.name for r in FaultReason)),
    ("fault_source", "u8", "", "ACC_STATUS.FaultSource", tuple(s.name for s in FaultSource)),
    ("e2e_errors", "u32", "frames", "received frames that failed an E2E check, all inputs", ()),
    ("ecu_page", "u8", "", "calibration page the ECU runs on", ("working", "reference")),
)


def _kind(pytype: type, choices: tuple) -> str:
    return "u8" if pytype is bool or choices else "i32" if pytype is int else "f32"


def _aligned(address: int, size: int) -> int:
    """Each value at a multiple of its size, as a compiler lays out an ECU's data (the gaps stay 0)."""
    return -(-address // size) * size


def _characteristics(address: int) -> list[Characteristic]:
    out = []

    def walk(obj: Any, path: tuple[str, ...]) -> None:
        nonlocal address
        hints = typing.get_type_hints(type(obj))
        for f in dataclasses.fields(obj):
            value, key = getattr(obj, f.name), path + (f.name,)
            if dataclasses.is_dataclass(value):
                walk(value, key)
                continue
            t, m = hints[f.name], f.metadata
            choices = tuple(m.get("choices") or ())
            if t is str and f.name == "controller":
                choices = tuple(REGISTRY)
            if t is bool:
                choices = ("false", "true")
            if t is str and not choices:
                continue  # free text: not calibration data
            if t not in (float, int, bool, str):  # pragma: no cover - a declaration the image cannot hold
                raise TypeError(f"{'.'.join(key)}: {t} has no XCP storage type")
            kind = _kind(t, choices)
            address = _aligned(address, _TYPES[kind][2])
            item = Characteristic(name=".".join((*path, m.get("key") or f.name)), address=address,
                                  kind=kind, unit=m.get("unit", ""), doc=m.get("doc", ""),
                                  lo=m.get("lo"), hi=m.get("hi"), choices=choices, key=key, pytype=t)
            address += item.size
            out.append(item)

    walk(EcuParams(), ())
    return out


def _measurements(address: int) -> list[Measurement]:
    out = []
    for name, kind, unit, doc, choices in _MEASURED:
        address = _aligned(address, _TYPES[kind][2])
        out.append(Measurement(name=name, address=address, kind=kind, unit=unit, doc=doc, choices=choices))
        address += out[-1].size
    return out


class Layout:
    """The image's map: characteristics and measurements by name, segment sizes, EPK."""

    def __init__(self):
        self.characteristics = _characteristics(CAL_BASE)
        self.measurements = _measurements(MEAS_BASE)
        last = self.characteristics[-1]
        self.cal_size = last.address + last.size - CAL_BASE
        lm = self.measurements[-1]
        self.meas_size = lm.address + lm.size - MEAS_BASE
        self.by_name: dict[str, Item] = {i.name: i for i in (*self.characteristics, *self.measurements)}
        # everything the A2L says of an item: an A2L with other limits, units or choices is another A2L
        shape = ";".join(f"{i.name}@{i.address:x}:{i.kind}:{i.limits()}:{i.unit}:{','.join(i.choices)}"
                         for i in self.by_name.values())
        self.epk = f"acc-hil {hashlib.sha256(shape.encode()).hexdigest()[:16]}"

    def item(self, name: str) -> Item:
        """The characteristic or measurement of that name, or a UserError naming the closest ones."""
        try:
            return self.by_name[name]
        except KeyError:
            import difflib
            near = difflib.get_close_matches(name, self.by_name, n=3)
            raise UserError(f"'{name}' is neither a parameter nor a measurement of this ECU"
                           + (f"; did you mean {', '.join(near)}?" if near else
                              " (see 'acc-hil params' and 'acc-hil xcp list')")) from None

    def characteristic(self, name: str) -> Characteristic:
        item = self.item(name)
        if not isinstance(item, Characteristic):
            raise UserError(f"'{name}' is a measurement, not a parameter: it cannot be written")
        return item

    def page_of(self, params: EcuParams) -> bytearray:
        """The calibration segment holding ``params``."""
        page = bytearray(self.cal_size)
        for c in self.characteristics:
            off = c.address - CAL_BASE
            page[off:off + c.size] = c.encode(_get(params, c.key))
        return page

    def params_of(self, page: bytes | bytearray, base: EcuParams, only: set[str] | None = None) -> EcuParams:
        """``base`` with the page's values; ``only``: just these characteristics (the rest keep base's exact
        values). ValueError naming the first characteristic whose bytes hold no valid value."""
        changes: dict[tuple[str, ...], Any] = {}
        for c in self.characteristics:
            if only is not None and c.name not in only:
                continue
            off = c.address - CAL_BASE
            try:
                changes[c.key] = c.value(page[off:off + c.size])
            except ValueError as e:
                raise ValueError(f"{c.name}: {e}") from None
        return replace_keys(base, changes)


def check_params(params: EcuParams) -> None:
    """Every table's own cross-field check (``check()``), as loading a file runs them; UserError if one fails."""
    for f in dataclasses.fields(params):
        table = getattr(params, f.name)
        if dataclasses.is_dataclass(table) and hasattr(table, "check"):
            table.check()
    params.check()


def _get(obj: Any, key: tuple[str, ...]) -> Any:
    for k in key:
        obj = getattr(obj, k)
    return obj


def replace_keys(obj: Any, changes: dict[tuple[str, ...], Any]) -> Any:
    """``obj`` (nested frozen dataclasses) with the values at these field paths replaced."""
    top: dict[str, Any] = {}
    nested: dict[str, dict[tuple[str, ...], Any]] = {}
    for key, v in changes.items():
        if len(key) == 1:
            top[key[0]] = v
        else:
            nested.setdefault(key[0], {})[key[1:]] = v
    for name, sub in nested.items():
        top[name] = replace_keys(getattr(obj, name), sub)
    return dataclasses.replace(obj, **top) if top else obj


LAYOUT = Layout()
