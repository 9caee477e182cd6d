"""The knobs a session turns: ECU parameters by key (``throttle.k_fe``), searched within bounds that lie inside
their declared ranges, mapped to and from the unit cube the optimisers work in."""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass
from typing import Any, Sequence

from acc_ecu.params import EcuParams
from hilbase.errors import UserError


@dataclass(frozen=True, kw_only=True)
class Declared:
    """What ``acc_ecu.params`` declares about one parameter."""

    key: str
    type: type
    lo: float | None
    hi: float | None
    unit: str


def declared(key: str) -> Declared:
    """The declaration of ``key`` (dotted, as ``acc-hil params`` prints it); UserError if there is none."""
    cls: Any = EcuParams
    *tables, name = key.split(".")
    for t in tables:
        fields = {f.name: f for f in dataclasses.fields(cls)}
        if t not in fields or not dataclasses.is_dataclass(typing.get_type_hints(cls)[t]):
            raise UserError(f"unknown parameter '{key}'; 'acc-hil params' lists them all")
        cls = typing.get_type_hints(cls)[t]
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    if name not in fields or dataclasses.is_dataclass(hints[name]):
        raise UserError(f"unknown parameter '{key}'; 'acc-hil params' lists them all")
    m = fields[name].metadata
    return Declared(key=key, type=hints[name], lo=m.get("lo"), hi=m.get("hi"), unit=m.get("unit", ""))


@dataclass(frozen=True, kw_only=True)
class Knob:
    """One searched parameter: continuous in [lo, hi] (on a log scale if ``log``), or one of ``choices``."""

    key: str
    lo: float = 0.0
    hi: float = 1.0
    log: bool = False
    choices: tuple[Any, ...] = ()

    def value(self, u: float) -> Any:
        """The parameter value at unit coordinate u in [0, 1], to 4 significant digits: calibrated.toml
        then holds exactly what was evaluated, in digits a calibration engineer reads."""
        u = min(1.0, max(0.0, u))
        if self.choices:
            return self.choices[min(int(u * len(self.choices)), len(self.choices) - 1)]
        if self.log:
            v = math.exp(math.log(self.lo) + u * (math.log(self.hi) - math.log(self.lo)))
        else:
            v = self.lo + u * (self.hi - self.lo)
        return min(self.hi, max(self.lo, float(f"{v:.4g}")))

    def unit(self, value: Any) -> float:
        """The unit coordinate of a value (the centre of its cell for a choice)."""
        if self.choices:
            return (self.choices.index(value) + 0.5) / len(self.choices)
        if self.hi == self.lo:
            return 0.5
        if self.log:
            return (math.log(value) - math.log(self.lo)) / (math.log(self.hi) - math.log(self.lo))
        return (value - self.lo) / (self.hi - self.lo)


def knob(key: str, lo: float | None = None, hi: float | None = None, log: bool = False,
         choices: Sequence[Any] = ()) -> Knob:
    """A knob on a declared parameter; bounds default to the declared range and must lie within it."""
    d = declared(key)
    if d.type is bool:
        return Knob(key=key, choices=tuple(choices) or (False, True))
    lo = d.lo if lo is None else lo
    hi = d.hi if hi is None else hi
    if lo is None or hi is None:
        raise UserError(f"'{key}' has no declared range to search in; give its bounds")
    if (d.lo is not None and lo < d.lo) or (d.hi is not None and hi > d.hi):
        unit = f" {d.unit}" if d.unit not in ("", "-") else ""
        raise UserError(f"bounds [{lo:g}, {hi:g}] for '{key}' lie outside its declared range [{d.lo}, {d.hi}]{unit}")
    if not lo <= hi:
        raise UserError(f"bounds [{lo:g}, {hi:g}] for '{key}': the lower bound is above the upper")
    if log and lo <= 0.0:
        raise UserError(f"'{key}' is searched on a log scale, so its lower bound must be above 0, got {lo:g}")
    return Knob(key=key, lo=float(lo), hi=float(hi), log=log)


def parse_bounds(text: str) -> tuple[str, float, float]:
    """``KEY=LO:HI`` (the ``--bounds`` option) as (key, lo, hi)."""
    key, sep, rng = text.partition("=")
    lo_s, sep2, hi_s = rng.partition(":")
    try:
        if not (sep and sep2):
            raise ValueError
        return key.strip(), float(lo_s), float(hi_s)
    except ValueError:
        raise UserError(f"--bounds '{text}': expected KEY=LO:HI, e.g. throttle.k_fe=0.5:8") from None
