"""Scenario files: the TOML schema, its validation, and profile evaluation at time t.

A scenario is checked whole before anything runs: every error names the key and
the reason (``targets[0].speed_mps: ...``). Unknown keys are refused too, since a
misspelt key silently ignored is a test that did not run.
"""

from __future__ import annotations

import math
import os
from dataclasses import replace
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from hilbase.errors import UserError
from hilbase.params import check_text, from_mapping, param, read_toml
from vehicle_sim.sensors import SensorNoise

LANES = (-1, 0, 1)
BUTTON_ACTIONS = ("set", "resume", "cancel")
# How long the driver's finger stays on a button (real presses last 0.1-0.3 s). The ECU counts a
# press begun during its start-up once its inputs are all there (radar's first frame comes after up
# to 50 ms); a 0.1 s press left a real-time ECU on a loaded host 50 ms to catch it.
PRESS_S = 0.3
VALUE_ACTIONS = {"set_speed": (0.0, 70.0), "time_gap": (0.8, 3.0), "accel_pedal": (0.0, 100.0)}
ACTIONS = BUTTON_ACTIONS + tuple(VALUE_ACTIONS) + ("brake_pedal", "main_switch")


@dataclass(frozen=True)
class Ego:
    initial_speed_mps: float
    set_speed_mps: float
    time_gap_s: float
    engaged: bool


@dataclass(frozen=True)
class Target:
    initial_gap_m: float
    lane: int
    speed_t_s: tuple[float, ...]
    speed_mps: tuple[float, ...]
    lane_change_at_s: float | None = None
    lane_change_to: int | None = None
    lane_change_duration_s: float = 2.0
    sine_amplitude_mps: float = 0.0
    sine_period_s: float = 20.0
    length_m: float = 4.5


@dataclass(frozen=True)
class DriverEvent:
    at_s: float
    action: str
    value: float = 0.0
    duration_s: float = 0.0


@dataclass(frozen=True)
class TakeOverParams:
    """What the driver does once told ACC is unavailable (a scenario's ``[driver]`` table)."""

    takes_over: bool = True
    reaction_s: float = param(1.2, 0.2, 5.0, "s", "from 'ACC unavailable' on the display to the driver braking")
    ttc_s: float = param(4.0, 1.0, 10.0, "s", "having taken over, the driver brakes below this time to collision ...")
    time_gap_s: float = param(0.8, 0.3, 3.0, "s", "... or below this time gap to the vehicle ahead")
    margin_mps2: float = param(1.0, 0.0, 5.0, "m/s^2", "braking this much harder than stopping 2 m behind needs")


FAULT_FRAME_KINDS = ("drop-one", "drop-burst", "lost", "delay", "bad-crc", "frozen", "frozen-data", "out-of-range",
                     "second-sender")
FAULT_BUS_KINDS = ("babble", "ecu-silent", "sensors-silent")
FAULT_KINDS = FAULT_FRAME_KINDS + FAULT_BUS_KINDS


@dataclass(frozen=True, kw_only=True)
class FaultSpec:
    """A fault to insert between the nodes and the bus (``[[faults]]``; see :mod:`calibration.inject`)."""

    kind: str
    frame: str | None = None     # the message, for the per-frame kinds
    at_s: float = 10.0
    duration_s: float = 1.0      # windowed kinds; lost, ecu-silent, sensors-silent last to the end
    frames: int = 5              # drop-burst
    delay_cycles: float = 1.0    # delay
    babble_id: int = 0x001

    def check(self, frames: tuple[str, ...]) -> None:
        """Refuse a frame the network does not define (``frames``: its message names)."""
        if self.frame is not None and self.frame not in frames:
            raise UserError(f"fault '{self.label}': unknown frame '{self.frame}'; known: {', '.join(frames)}")

    @property
    def label(self) -> str:
        return f"{self.frame}/{self.kind}" if self.frame else self.kind

    @property
    def end_s(self) -> float:
        if self.kind in ("lost", "ecu-silent", "sensors-silent"):
            return math.inf
        return self.at_s + self.duration_s


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    duration_s: float
    ego: Ego
    targets: tuple[Target, ...]
    grade_t_s: tuple[float, ...]
    grade: tuple[float, ...]
    driver_events: tuple[DriverEvent, ...]
    noise: bool
    seed: int
    vehicle: str | None = None
    sensor_noise: SensorNoise = SensorNoise()
    takeover: TakeOverParams = TakeOverParams()
    faults: tuple[FaultSpec, ...] = ()  # injected between the nodes and the bus (SIL only; calibration.inject)

    def grade_at(self, t_s: float) -> float:
        return float(np.interp(t_s, self.grade_t_s, self.grade))

    def without_noise(self) -> "Scenario":
        return replace(self, noise=False)


class _Table:
    """Typed, range-checked reads from one TOML table, naming the full key on error."""

    def __init__(self, data: Any, where: str):
        if not isinstance(data, dict):
            raise UserError(f"'{where.rstrip('.') or 'file'}' must be a table")
        self.data, self.where, self.used = data, where, set()

    def _get(self, key, required, default):
        self.used.add(key)
        if key not in self.data:
            if required:
                raise UserError(f"missing key '{self.where}{key}'")
            return default, False
        return self.data[key], True

    def number(self, key, lo=None, hi=None, required=True, default=None, integer=False):
        v, present = self._get(key, required, default)
        if not present:
            return v
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)):
            raise UserError(f"'{self.where}{key}' must be {'an integer' if integer else 'a number'}, got {v!r}")
        if not math.isfinite(v) or (lo is not None and v < lo) or (hi is not None and v > hi):
            raise UserError(f"'{self.where}{key}' = {v} is out of range [{lo}, {hi}]")
        return v if integer else float(v)

    def boolean(self, key, required=True, default=None):
        v, present = self._get(key, required, default)
        if present and not isinstance(v, bool):
            raise UserError(f"'{self.where}{key}' must be true or false, got {v!r}")
        return v

    def string(self, key, required=True, default=None, choices=None):
        v, present = self._get(key, required, default)
        if present and not isinstance(v, str):
            raise UserError(f"'{self.where}{key}' must be a string, got {v!r}")
        if present:
            check_text(self.where + key, v)
        if present and choices is not None and v not in choices:
            raise UserError(f"'{self.where}{key}' = '{v}' is unknown; use one of: {', '.join(map(str, choices))}")
        return v

    def series(self, key, lo=None, hi=None, required=True, default=None, increasing=False):
        v, present = self._get(key, required, default)
        if not present:
            return v
        if not isinstance(v, list) or not v:
            raise UserError(f"'{self.where}{key}' must be a non-empty array of numbers")
        for i, x in enumerate(v):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise UserError(f"'{self.where}{key}[{i}]' must be a number, got {x!r}")
            if (lo is not None and x < lo) or (hi is not None and x > hi):
                raise UserError(f"'{self.where}{key}[{i}]' = {x} is out of range [{lo}, {hi}]")
        if increasing and any(b <= a for a, b in zip(v, v[1:])):
            raise UserError(f"'{self.where}{key}' breakpoints must be strictly increasing")
        return tuple(float(x) for x in v)

    def tables(self, key):
        v, present = self._get(key, False, [])
        if not isinstance(v, list):
            raise UserError(f"'{self.where}{key}' must be an array of tables ([[{key}]])")
        return [_Table(x, f"{self.where}{key}[{i}].") for i, x in enumerate(v)]

    def table(self, key, required=True):
        v, present = self._get(key, required, {})
        return _Table(v, f"{self.where}{key}.")

    def done(self):
        extra = sorted(set(self.data) - self.used)
        if extra:
            raise UserError(f"unknown key '{self.where}{extra[0]}'")


def _target(t: _Table, duration_s: float) -> Target:
    gap = t.number("initial_gap_m", 0.5, 500.0)
    lane = t.number("lane", integer=True)
    if lane not in LANES:
        raise UserError(f"'{t.where}lane' = {lane} is unknown; use -1, 0 or 1")
    ts = t.series("speed_t_s", 0.0, None, increasing=True)
    vs = t.series("speed_mps", 0.0, 70.0)
    if len(ts) != len(vs):
        raise UserError(f"'{t.where}speed_t_s' and '{t.where}speed_mps' must have the same length")
    at = t.number("lane_change_at_s", 0.0, duration_s, required=False)
    to = t.number("lane_change_to", integer=True, required=False)
    if (at is None) != (to is None):
        raise UserError(f"'{t.where}lane_change_at_s' and '{t.where}lane_change_to' go together")
    if to is not None and to not in LANES:
        raise UserError(f"'{t.where}lane_change_to' = {to} is unknown; use -1, 0 or 1")
    dur = t.number("lane_change_duration_s", 0.5, 10.0, required=False, default=2.0)
    amp = t.number("speed_sine_amplitude_mps", 0.0, 20.0, required=False, default=0.0)
    period = t.number("speed_sine_period_s", 1.0, 600.0, required=False, default=20.0)
    if amp and amp > min(vs):
        raise UserError(f"'{t.where}speed_sine_amplitude_mps' = {amp} would make the speed negative")
    length = t.number("length_m", 2.0, 20.0, required=False, default=4.5)
    t.done()
    return Target(gap, lane, ts, vs, at, to, dur, amp, period, length)


def _event(e: _Table, duration_s: float) -> DriverEvent:
    at = e.number("at_s", 0.0, duration_s)
    action = e.string("action", choices=ACTIONS)
    value, dur = 0.0, 0.0
    if action in VALUE_ACTIONS:
        lo, hi = VALUE_ACTIONS[action]
        value = e.number("value", lo, hi)
    elif action == "main_switch":
        value = float(e.boolean("value"))
    if action in ("brake_pedal", "accel_pedal"):
        dur = e.number("duration_s", 0.0, duration_s, required=False, default=1.0)
    e.done()
    return DriverEvent(at, action, value, dur)


def _fault(f: _Table, duration_s: float) -> FaultSpec:
    kind = f.string("kind", choices=FAULT_KINDS)
    frame = f.string("frame", required=kind in FAULT_FRAME_KINDS, default=None)
    if frame is not None and kind not in FAULT_FRAME_KINDS:
        raise UserError(f"'{f.where}frame': fault '{kind}' acts on the bus, not on one frame; remove 'frame'")
    spec = FaultSpec(kind=kind, frame=frame, at_s=f.number("at_s", 0.0, duration_s),
                     duration_s=f.number("duration_s", 0.0, 3600.0, required=False, default=1.0),
                     frames=f.number("frames", 1, 10_000, required=False, default=5, integer=True),
                     delay_cycles=f.number("delay_cycles", 0.0, 100.0, required=False, default=1.0),
                     babble_id=f.number("babble_id", 0, 0x7FF, required=False, default=1, integer=True))
    f.done()
    return spec


def _check_presses(events: tuple[DriverEvent, ...], engaged: bool) -> None:
    """Two presses of one button closer than a press lasts would merge into one: refuse them."""
    last = {"set": (0.0, "the press of Set at t = 0 (engaged = true)")} if engaged else {}
    for e in events:
        if e.action not in BUTTON_ACTIONS:
            continue
        if e.action in last and e.at_s - last[e.action][0] < PRESS_S - 1e-9:  # 4.3 - 4.0 < 0.3 in floats
            raise UserError(f"driver_events: '{e.action}' at {e.at_s} s comes less than {PRESS_S} s after "
                            f"{last[e.action][1]}; a press lasts {PRESS_S} s, space them further apart")
        last[e.action] = (e.at_s, f"the '{e.action}' at {e.at_s} s")


def parse(data: dict, source: str) -> Scenario:
    """Validate a parsed TOML document; raise UserError("<source>: <key>: <reason>")."""
    try:
        top = _Table(data, "")
        name = top.string("name")
        description = top.string("description", required=False, default="")
        duration = top.number("duration_s", 0.1, 3600.0)
        eg = top.table("ego")
        ego = Ego(eg.number("initial_speed_mps", 0.0, 70.0), eg.number("set_speed_mps", 0.0, 70.0),
                  eg.number("time_gap_s", 0.8, 3.0), eg.boolean("engaged", required=False, default=True))
        eg.done()
        targets = tuple(_target(t, duration) for t in top.tables("targets"))
        road = top.table("road", required=False)
        grade_t = road.series("grade_t_s", 0.0, None, required=False, default=(0.0,), increasing=True)
        grade = road.series("grade", -0.3, 0.3, required=False, default=(0.0,))
        if len(grade_t) != len(grade):
            raise UserError("'road.grade_t_s' and 'road.grade' must have the same length")
        road.done()
        events = tuple(sorted((_event(e, duration) for e in top.tables("driver_events")), key=lambda e: e.at_s))
        _check_presses(events, ego.engaged)
        sensors = top.table("sensors", required=False)
        noise = sensors.boolean("noise", required=False, default=True)
        seed = sensors.number("seed", 0, 2**32 - 1, required=False, default=1, integer=True)
        sigmas = {k: v for k, v in sensors.data.items() if k not in sensors.used}
        sensor_noise = from_mapping(SensorNoise, sigmas, "sensors.")
        sensors.used.update(sigmas)
        faults = tuple(_fault(f, duration) for f in top.tables("faults"))
        driver = top.table("driver", required=False)
        takeover = from_mapping(TakeOverParams, driver.data, "driver.")
        driver.used.update(driver.data)
        vehicle = top.string("vehicle", required=False, default=None)
        top.done()
    except UserError as e:
        raise UserError(f"{source}: {e}") from None
    return Scenario(name, description, duration, ego, targets, grade_t, grade, events, noise, seed, vehicle,
                    sensor_noise, takeover, faults)


def _builtin_dir():
    return resources.files("vehicle_sim") / "scenarios"


def builtin_names() -> list[str]:
    return sorted(p.name[:-5] for p in _builtin_dir().iterdir() if p.name.endswith(".toml"))


def table3_names() -> list[str]:
    """The built-ins that are the report's Table 3 rows: all but the sinusoidal lead of Fig. 20 and the
    calibration sessions' approach scenarios."""
    return [n for n in builtin_names() if not n.startswith(("lead-sinusoidal", "approach-"))]


def load(name_or_path: str | os.PathLike) -> Scenario:
    """A built-in scenario by name, or any TOML file by path."""
    s = str(name_or_path)
    if s in builtin_names():
        path = Path(str(_builtin_dir() / f"{s}.toml"))
    elif s.endswith(".toml") or os.sep in s or Path(s).exists():
        path = Path(s)
    else:
        raise UserError(f"unknown scenario '{s}'; run 'acc-hil scenarios' to list the built-ins, or give a .toml path")
    return parse(read_toml(path), str(path))
