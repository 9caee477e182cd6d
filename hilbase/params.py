"""Typed TOML files: declared once as dataclasses, loaded, checked, listed.

Every TOML file of the project (the ECU's calibration, a vehicle, a scenario) is
read here. A key is a dataclass field, made with :func:`param` where it has a
unit, a range, a doc or a fixed set of values; its type says what the file holds:
a number, integer, boolean or string (``| None``: optional), a series
``tuple[float, ...]``, a table (a dataclass) or an array of tables
(``tuple[SomeDataclass, ...]``). Loading, validation and listing are derived
from that declaration, so a key can never be added in one place and forgotten in
another, and every error is one line naming the full key.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import tomllib
import typing
import unicodedata
from pathlib import Path
from typing import Any, Collection, Mapping, TypeVar

from hilbase.errors import UserError

T = TypeVar("T")


def param(default: Any = dataclasses.MISSING, lo: float | None = None, hi: float | None = None,
          unit: str = "", doc: str = "", *, choices: tuple | None = None, increasing: bool = False,
          key: str | None = None) -> Any:
    """A declared field: default (none: the key is required), inclusive range [lo, hi] (of each element, for a
    series), unit, doc; ``choices`` the values allowed, ``increasing`` a series of strictly increasing breakpoints,
    ``key`` the name in the file where it differs from the field's."""
    return dataclasses.field(default=default, metadata={"lo": lo, "hi": hi, "unit": unit, "doc": doc,
                                                        "choices": choices, "increasing": increasing, "key": key})


def _key(f: dataclasses.Field) -> str:
    return f.metadata.get("key") or f.name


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


_KINDS = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}


def _check_number(key: str, value: int | float, meta: Mapping[str, Any], want: type) -> float | int:
    if want is int and not isinstance(value, int):
        raise UserError(f"'{key}' must be an integer, got {value!r}")
    if not math.isfinite(value):
        raise UserError(f"'{key}' must be finite, got {value!r}")
    lo, hi = meta.get("lo"), meta.get("hi")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        unit = meta.get("unit") or ""
        raise UserError(f"'{key}' = {value} is out of range [{lo}, {hi}] {unit}".rstrip())
    return float(value) if want is float else value


def _scalar(key: str, value: Any, types: tuple[type, ...], meta: Mapping[str, Any]) -> Any:
    """A value of one of ``types`` (several for a union such as ``float | bool``), picked by how the file writes it."""
    if not set(types) <= set(_KINDS):  # pragma: no cover - a declaration error, not a user error
        raise TypeError(f"unsupported parameter type {types} for {key}")
    if isinstance(value, bool):
        kind = bool
    elif isinstance(value, (int, float)):
        kind = float if float in types else int  # an integer is a number too
    else:
        kind = str if isinstance(value, str) else None
    if kind not in types:
        raise UserError(f"'{key}' must be {' or '.join(_KINDS[t] for t in types)}, got {value!r}")
    v = value if kind is bool else check_text(key, value) if kind is str else _check_number(key, value, meta, kind)
    choices = meta.get("choices")
    if choices is not None and v not in choices:
        raise UserError(f"'{key}' = {v!r} is unknown; use one of: {', '.join(map(str, choices))}")
    return v


def _read(key: str, value: Any, want: Any, meta: Mapping[str, Any]) -> Any:
    """One value of the declared type: a table, an array of tables, a series (a non-empty array) or a scalar."""
    if dataclasses.is_dataclass(want):
        if not isinstance(value, Mapping):
            raise UserError(f"'{key}' must be a table")
        return from_mapping(want, value, key + ".")
    if typing.get_origin(want) is tuple:  # tuple[X, ...]
        item = typing.get_args(want)[0]
        if dataclasses.is_dataclass(item):
            if not isinstance(value, list) or not all(isinstance(x, Mapping) for x in value):
                raise UserError(f"'{key}' must be an array of tables ([[{key}]])")
            return tuple(from_mapping(item, x, f"{key}[{i}].") for i, x in enumerate(value))
        if not isinstance(value, list) or not value:
            raise UserError(f"'{key}' must be a non-empty array, got {value!r}")
        xs = tuple(_scalar(f"{key}[{i}]", x, (item,), meta) for i, x in enumerate(value))
        if meta.get("increasing") and any(b <= a for a, b in zip(xs, xs[1:])):
            raise UserError(f"'{key}' breakpoints must be strictly increasing")
        return xs
    return _scalar(key, value, tuple(t for t in typing.get_args(want) if t is not type(None)) or (want,), meta)


def _qualified(msg: str, prefix: str, keys: Collection[str]) -> str:
    """A ``check()`` names keys as its own table has them ('lane'): put them where the table sits in the file
    ('targets[0].lane'), since a table in an array does not know its index; naming none, name the table."""
    if not prefix or f"'{prefix}" in msg:
        return msg
    out = re.sub(r"'([^']+)'", lambda m: f"'{prefix}{m[1]}'" if m[1] in keys else m[0], msg)
    return out if out != msg else f"{prefix.rstrip('.')}: {msg}"


def from_mapping(cls: type[T], data: Mapping[str, Any], prefix: str = "") -> T:
    """Build ``cls`` from a mapping; unknown or missing keys, wrong types and out-of-range values are refused,
    then ``cls.check()``, if any, sees the whole table."""
    hints = typing.get_type_hints(cls)
    fields = {_key(f): f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise UserError(f"unknown key '{prefix}{unknown[0]}' (known: {', '.join(fields)})")
    kwargs: dict[str, Any] = {}
    for key, f in fields.items():
        if key in data:
            kwargs[f.name] = _read(prefix + key, data[key], hints[f.name], f.metadata)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise UserError(f"missing key '{prefix}{key}'")
    obj = cls(**kwargs)
    check = getattr(obj, "check", None)
    if check is not None:
        try:
            check()
        except UserError as e:
            raise UserError(_qualified(str(e), prefix, fields)) from None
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
            rows += describe(value, prefix + _key(f) + ".")
        else:
            m = f.metadata
            rows.append((prefix + _key(f), value, m.get("unit", ""), m.get("lo"), m.get("hi"), m.get("doc", "")))
    return rows


def to_toml(obj: Any, only: Mapping[str, str] | None = None) -> str:
    """The parameter set as a TOML file that ``load`` reads back, each value commented with unit, range, doc.

    ``only``: write just these keys, each commented with unit, range and the note given instead of the doc
    (a file of what changed, over a base)."""
    top, tables = [], {}
    for key, value, unit, lo, hi, doc in describe(obj):
        if only is not None and key not in only:
            continue
        note = doc if only is None else only[key]
        table, _, name = key.rpartition(".")
        rng = f"[{lo}, {hi}]" if lo is not None or hi is not None else ""
        comment = " ".join(part for part in (unit, rng, note) if part)
        line = f"{name} = {toml_value(value)}" + (f"  # {comment}" if comment else "")
        (tables.setdefault(table, []) if table else top).append(line)
    parts = ["\n".join(top)] + [f"[{t}]\n" + "\n".join(lines) for t, lines in tables.items()]
    return "\n\n".join(p for p in parts if p) + "\n"


def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(v)
