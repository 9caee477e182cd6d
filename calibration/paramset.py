"""Parameter sets as files: what differs between two, one laid over another, only what changed.

A calibration file need not list every parameter: whatever it leaves out keeps the default
(or, merged, the base's value). So a session writes only the values it changed, and
``acc-hil params diff`` / ``merge`` work on the loaded, range-checked sets, never on text.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any, Mapping

from acc_ecu.params import EcuParams
from hilbase import params as hparams
from hilbase.errors import UserError


def flat(p: EcuParams) -> dict[str, tuple[Any, str, Any, Any, str]]:
    """key -> (value, unit, lo, hi, doc) for every parameter."""
    return {key: (value, unit, lo, hi, doc) for key, value, unit, lo, hi, doc in hparams.describe(p)}


def diff(a: EcuParams, b: EcuParams) -> list[dict]:
    """Every parameter whose value differs, in declaration order, with unit and declared range."""
    fa, fb = flat(a), flat(b)
    return [{"key": k, "a": fa[k][0], "b": fb[k][0], "unit": fa[k][1], "lo": fa[k][2], "hi": fa[k][3]}
            for k in fa if fa[k][0] != fb[k][0]]


def diff_text(rows: list[dict], name_a: str, name_b: str) -> str:
    """The diff as an aligned table for the terminal."""
    if not rows:
        return f"{name_a} and {name_b} are the same parameter set\n"
    width = max(len(r["key"]) for r in rows)
    lines = [f"{'parameter':<{width}}  {name_a} -> {name_b}"]
    for r in rows:
        rng = f"[{r['lo']}, {r['hi']}]" if r["lo"] is not None or r["hi"] is not None else ""
        lines.append(f"{r['key']:<{width}}  {r['a']!r} -> {r['b']!r}  {r['unit']} {rng}".rstrip())
    return "\n".join(lines) + "\n"


def nested(values: Mapping[str, Any]) -> dict[str, Any]:
    """{"switching.t_safety": 1.3} as {"switching": {"t_safety": 1.3}}."""
    out: dict[str, Any] = {}
    for key, v in values.items():
        *tables, name = key.split(".")
        d = out
        for t in tables:
            d = d.setdefault(t, {})
        d[name] = v
    return out


def _deep_merge(base: dict, over: Mapping) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _deep_merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), dict) else v
    return out


def apply(base: EcuParams, values: Mapping[str, Any]) -> EcuParams:
    """``base`` with ``values`` (dotted keys) set, checked as a file would be: ranges and cross-checks."""
    return hparams.from_mapping(EcuParams, _deep_merge(dataclasses.asdict(base), nested(values)))


def merge_files(base: str | os.PathLike, overlay: str | os.PathLike) -> EcuParams:
    """The base file over the defaults, then the overlay file's values over that."""
    over = hparams.read_toml(overlay)
    try:
        return hparams.from_mapping(EcuParams, _deep_merge(dataclasses.asdict(hparams.load(EcuParams, base)), over))
    except UserError as e:
        raise UserError(f"{overlay}: {e}") from None


def overlay_toml(base: EcuParams, new: EcuParams, header: str = "") -> str:
    """A calibration file holding only what ``new`` changes from ``base`` (plus ``source``), each value
    commented with what it was."""
    fb, fn = flat(base), flat(new)
    changed = {k: f"was {fb[k][0]!r}" for k in fn if fn[k][0] != fb[k][0]}
    return "".join(f"# {h}\n" for h in header.splitlines()) + hparams.to_toml(new, only=changed)
