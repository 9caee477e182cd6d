"""Typed parameter sets: declared once as dataclasses, loaded from TOML, range-checked.

A parameter is a dataclass field made with :func:`param`; its metadata holds the
unit, the allowed range and a one-line doc. Loading, validation and listing are
derived from that declaration, so a value can never be added in one place and
forgotten in another.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
import typing
import unicodedata
from pathlib import Path
from typing import Any, Mapping, TypeVar

from hilbase.errors import UserError

T = TypeVar("T")


def param(default: Any, lo: float | None = None, hi: float | None = None,
          unit: str = "", doc: str = "") -> Any:
    """A calibratable field: default, inclusive range [lo, hi], unit, doc."""
    return dataclasses.field(default=default, metadata={"lo": lo, "hi": hi, "unit": unit, "doc": doc})


def read_toml(path: str | os.PathLike) -> dict[str, Any]:
    """Parse a TOML file, turning every failure into one UserError line."""
    p = Path(path)
    try:
        with p.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise UserError(f"{p}: file not found") from None
    except IsADirectoryError:
        raise UserError(f"{p}: is a directory, expected a TOML file") from None
    except tomllib.TOMLDecodeError as e:
        raise UserError(f"{p}: malformed TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise UserError(f"{p}: not UTF-8 text (byte 0x{e.object[e.start]:02x} at offset {e.start}); "
                        f"TOML files must be saved as UTF-8") from None


def check_text(key: str, value: str) -> str:
    """A string from a file, refused if it holds control characters (a NUL, an escape...): they have no
    meaning in a name, a path or a description, and break whatever prints or opens them."""
    for c in value:
        if c not in "\t\n" and unicodedata.category(c) == "Cc":
            raise UserError(f"'{key}' contains the control character U+{ord(c):04X}; remove it")
    return value


def _check_number(key: str, value: Any, f: dataclasses.Field, want: type) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UserError(f"'{key}' must be a number, got {value!r}")
    if want is int and not isinstance(value, int):
        raise UserError(f"'{key}' must be an integer, got {value!r}")
    if not math.isfinite(value):
        raise UserError(f"'{key}' must be finite, got {value!r}")
    lo, hi = f.metadata.get("lo"), f.metadata.get("hi")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        unit = f.metadata.get("unit") or ""
        raise UserError(f"'{key}' = {value} is out of range [{lo}, {hi}] {unit}".rstrip())
    return float(value) if want is float else value


def from_mapping(cls: type[T], data: Mapping[str, Any], prefix: str = "") -> T:
    """Build ``cls`` from a mapping; unknown keys, wrong types and out-of-range values are refused."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise UserError(f"unknown key '{prefix}{unknown[0]}' (known: {', '.join(fields)})")
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        f, want, key = fields[name], hints[name], prefix + name
        if dataclasses.is_dataclass(want):
            if not isinstance(value, Mapping):
                raise UserError(f"'{key}' must be a table")
            kwargs[name] = from_mapping(want, value, key + ".")
        elif want in (int, float):
            kwargs[name] = _check_number(key, value, f, want)
        elif want is bool:
            if not isinstance(value, bool):
                raise UserError(f"'{key}' must be true or false, got {value!r}")
            kwargs[name] = value
        elif want is str:
            if not isinstance(value, str):
                raise UserError(f"'{key}' must be a string, got {value!r}")
            kwargs[name] = check_text(key, value)
        else:  # pragma: no cover - a declaration error, not a user error
            raise TypeError(f"unsupported parameter type {want} for {key}")
    obj = cls(**kwargs)
    check = getattr(obj, "check", None)
    if check is not None:
        try:
            check()
        except UserError as e:  # a table used in several places names its keys without the table
            table = prefix.rstrip(".")
            raise UserError(str(e) if not table or f"'{prefix}" in str(e) else f"{table}: {e}") from None
    return obj


def load(cls: type[T], path: str | os.PathLike | None) -> T:
    """Defaults when ``path`` is None, else the TOML file over the defaults."""
    if path is None:
        return cls()
    try:
        return from_mapping(cls, read_toml(path))
    except UserError as e:
        msg = str(e)
        raise UserError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None


def describe(obj: Any, prefix: str = "") -> list[tuple[str, Any, str, Any, Any, str]]:
    """Flatten a parameter set to rows (key, value, unit, lo, hi, doc) for listing."""
    rows = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            rows += describe(value, prefix + f.name + ".")
        else:
            m = f.metadata
            rows.append((prefix + f.name, value, m.get("unit", ""), m.get("lo"), m.get("hi"), m.get("doc", "")))
    return rows


def to_toml(obj: Any) -> str:
    """The parameter set as a TOML file that ``load`` reads back, each value commented with unit, range, doc."""
    top, tables = [], {}
    for key, value, unit, lo, hi, doc in describe(obj):
        table, _, name = key.rpartition(".")
        rng = f" [{lo}, {hi}]" if lo is not None or hi is not None else ""
        line = f"{name} = {_toml_value(value)}" + (f"  # {unit}{rng} {doc}".rstrip() if unit or rng or doc else "")
        (tables.setdefault(table, []) if table else top).append(line)
    parts = ["\n".join(top)] + [f"[{t}]\n" + "\n".join(lines) for t, lines in tables.items()]
    return "\n\n".join(p for p in parts if p) + "\n"


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(v)
