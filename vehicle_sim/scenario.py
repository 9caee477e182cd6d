"""Scenario files: the TOML schema, its validation, and profile evaluation at time t.

The file's tables are declared here as dataclasses and read by
:func:`hilbase.params.from_mapping`, so a scenario is checked whole before anything
runs and every error names the key and the reason (``targets[0].speed_mps[1]``).
Unknown keys are refused too, since a misspelt key silently ignored is a test that
did not run.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from hilbase.errors import UserError
from hilbase.params import from_mapping, param, read_toml
from vehicle_sim.sensors import SensorNoise

MAX_DURATION_S = 3600.0
LANES = (-1, 0, 1)
BUTTON_ACTIONS = ("set", "resume", "cancel")
# How long the driver's finger stays on a button (real presses last 0.1-0.3 s). The ECU counts a
# press begun during its start-up once its inputs are all there (radar's first frame comes after up
# to 50 ms); a 0.1 s press left a real-time ECU on a loaded host 50 ms to catch it.
PRESS_S = 0.3
VALUE_ACTIONS = {"set_speed": (0.0, 70.0), "time_gap": (0.8, 3.0), "accel_pedal": (0.0, 100.0)}
PEDALS = ("brake_pedal", "accel_pedal")
PEDAL_HELD_S = 1.0  # a pedal event without duration_s
ACTIONS = BUTTON_ACTIONS + tuple(VALUE_ACTIONS) + ("brake_pedal", "main_switch")


@dataclass(frozen=True)
class Ego:
    """The car under test and the driver's ACC settings at t = 0 (``[ego]``)."""

    initial_speed_mps: float = param(lo=0.0, hi=70.0, unit="m/s", doc="speed at t = 0")
    set_speed_mps: float = param(lo=0.0, hi=70.0, unit="m/s", doc="the driver's set speed")
    time_gap_s: float = param(lo=0.8, hi=3.0, unit="s", doc="the driver's time-gap setting")
    engaged: bool = param(True, doc="Set pressed at t = 0")


@dataclass(frozen=True, kw_only=True)
class Target:
    """Another car (``[[targets]]``): a speed profile, optionally a sinusoid on it and a lane change."""

    initial_gap_m: float = param(lo=0.5, hi=500.0, unit="m", doc="bumper to bumper, ahead of ego")
    lane: int = param(choices=LANES, doc="0 ego lane, -1 right, +1 left")
    speed_t_s: tuple[float, ...] = param(lo=0.0, unit="s", doc="speed profile breakpoints", increasing=True)
    speed_mps: tuple[float, ...] = param(lo=0.0, hi=70.0, unit="m/s",
                                         doc="speed at the breakpoints, piecewise linear, held at the ends")
    lane_change_at_s: float | None = param(None, 0.0, MAX_DURATION_S, "s", "the lane change begins")
    lane_change_to: int | None = param(None, choices=LANES, doc="the lane it changes to")
    lane_change_duration_s: float = param(2.0, 0.5, 10.0, "s", "how long the lane change takes")
    sine_amplitude_mps: float = param(0.0, 0.0, 20.0, "m/s", "a sinusoid added to the profile",
                                      key="speed_sine_amplitude_mps")
    sine_period_s: float = param(20.0, 1.0, 600.0, "s", "its period", key="speed_sine_period_s")
    length_m: float = param(4.5, 2.0, 20.0, "m", "body length")

    def check(self) -> None:
        if len(self.speed_t_s) != len(self.speed_mps):
            raise UserError("'speed_t_s' and 'speed_mps' must have the same length")
        if (self.lane_change_at_s is None) != (self.lane_change_to is None):
            raise UserError("'lane_change_at_s' and 'lane_change_to' go together")
        if self.sine_amplitude_mps > min(self.speed_mps):
            raise UserError(f"'speed_sine_amplitude_mps' = {self.sine_amplitude_mps} would make the speed negative")


@dataclass(frozen=True)
class DriverEvent:
    """What the driver does at ``at_s`` (``[[driver_events]]``); ``value`` and ``duration_s`` as the action takes."""

    at_s: float = param(lo=0.0, hi=MAX_DURATION_S, unit="s", doc="when")
    action: str = param(choices=ACTIONS, doc="a button, a setting, a pedal or the main switch")
    value: float | bool | None = param(None, doc="the setting, the accelerator's %, or the main switch on or off")
    duration_s: float | None = param(None, 0.0, MAX_DURATION_S, "s", f"a pedal is held (default {PEDAL_HELD_S} s)")

    def check(self) -> None:
        """The keys the action takes, ``value`` in its range for the action."""
        rng = VALUE_ACTIONS.get(self.action)
        takes = "a number" if rng else "true or false" if self.action == "main_switch" else None
        if takes is None and self.value is not None:
            raise UserError(f"'value' does not apply to '{self.action}'; remove it")
        if takes is not None and self.value is None:
            raise UserError(f"missing key 'value' ('{self.action}' takes {takes})")
        if takes is not None and isinstance(self.value, bool) != (rng is None):
            raise UserError(f"'value' must be {takes} for '{self.action}', got {self.value!r}")
        if rng and not rng[0] <= self.value <= rng[1]:
            raise UserError(f"'value' = {self.value} is out of range [{rng[0]}, {rng[1]}] for '{self.action}'")
        if self.duration_s is not None and self.action not in PEDALS:
            raise UserError(f"'duration_s' does not apply to '{self.action}', only pedals are held; remove it")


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

    kind: str = param(choices=FAULT_KINDS, doc="what goes wrong")
    frame: str | None = param(None, doc="the message, for the per-frame kinds")
    at_s: float = param(lo=0.0, hi=MAX_DURATION_S, unit="s", doc="when it begins")
    duration_s: float = param(1.0, 0.0, MAX_DURATION_S, "s",
                              "windowed kinds; lost, ecu-silent, sensors-silent last to the end")
    frames: int = param(5, 1, 10_000, "frames", "drop-burst")
    delay_cycles: float = param(1.0, 0.0, 100.0, "cycles", "delay")
    babble_id: int = param(0x001, 0, 0x7FF, "", "the id babble floods the bus with")

    def check(self, frames: tuple[str, ...] | None = None) -> None:
        """Refuse a fault that cannot be inserted: a per-frame kind without a frame, a bus kind with one, and,
        given the network's message names (``frames``), a frame the network does not define."""
        if self.kind in FAULT_FRAME_KINDS and self.frame is None:
            raise UserError(f"missing key 'frame' (fault '{self.kind}' acts on one frame)")
        if self.kind in FAULT_BUS_KINDS and self.frame is not None:
            raise UserError(f"'frame' = '{self.frame}' does not apply to fault '{self.kind}', which acts on the bus; "
                            f"remove it")
        if frames is not None and self.frame is not None and self.frame not in frames:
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
class _Road:
    """The road's grade over time (``[road]``)."""

    grade_t_s: tuple[float, ...] = param((0.0,), 0.0, None, "s", "grade profile breakpoints", increasing=True)
    grade: tuple[float, ...] = param((0.0,), -0.3, 0.3, "-", "rise over run at the breakpoints, piecewise linear")

    def check(self) -> None:
        if len(self.grade_t_s) != len(self.grade):
            raise UserError("'grade_t_s' and 'grade' must have the same length")


@dataclass(frozen=True)
class _Sensors(SensorNoise):
    """``[sensors]``: the noise switch and its seed beside the noise levels."""

    noise: bool = param(True, doc="false: every measurement exact")
    seed: int = param(1, 0, 2**32 - 1, "", "of the noise generator")


@dataclass(frozen=True, kw_only=True)
class _TopLevel:
    """A scenario file's top-level keys that a :class:`Scenario` holds as the file has them."""

    name: str = param(doc="names the run and its output folder")
    description: str = param("", doc="one line, listed by acc-hil scenarios")
    duration_s: float = param(lo=0.1, hi=MAX_DURATION_S, unit="s", doc="how long the run lasts")
    vehicle: str | None = param(None, doc="a built-in vehicle or a vehicle TOML file (acc-hil run --vehicle)")
    ego: Ego
    targets: tuple[Target, ...] = ()
    driver_events: tuple[DriverEvent, ...] = ()
    faults: tuple[FaultSpec, ...] = ()  # injected between the nodes and the bus (SIL only; calibration.inject)


@dataclass(frozen=True, kw_only=True)
class Scenario(_TopLevel):
    """A scenario as it runs: driver events in time order, the file's ``[road]``, ``[sensors]`` and ``[driver]``
    tables flattened into fields of their own (so that a run can replace one, e.g. ``noise``)."""

    grade_t_s: tuple[float, ...]
    grade: tuple[float, ...]
    noise: bool
    seed: int
    sensor_noise: SensorNoise
    takeover: TakeOverParams

    def grade_at(self, t_s: float) -> float:
        return float(np.interp(t_s, self.grade_t_s, self.grade))

    def without_noise(self) -> "Scenario":
        return dataclasses.replace(self, noise=False)


def _fields(obj: Any, cls: type) -> dict[str, Any]:
    """The values of ``obj`` (of a subclass of ``cls``) that ``cls`` declares."""
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(cls)}


def _timeline(events: tuple[DriverEvent, ...]) -> tuple[DriverEvent, ...]:
    """Driver events in time order, each pedal with how long it is held."""
    held = (dataclasses.replace(e, duration_s=PEDAL_HELD_S) if e.action in PEDALS and e.duration_s is None else e
            for e in events)
    return tuple(sorted(held, key=lambda e: e.at_s))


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


@dataclass(frozen=True, kw_only=True)
class _File(_TopLevel):
    """A scenario file as written, its tables nested; :meth:`scenario` makes the :class:`Scenario` of it."""

    road: _Road = _Road()
    sensors: _Sensors = _Sensors()
    driver: TakeOverParams = TakeOverParams()

    def check(self) -> None:
        """What no single table knows: times within the run, and presses of one button a press apart."""
        times = ([(f"targets[{i}].lane_change_at_s", t.lane_change_at_s) for i, t in enumerate(self.targets)]
                 + [(f"driver_events[{i}].{k}", getattr(e, k)) for i, e in enumerate(self.driver_events)
                    for k in ("at_s", "duration_s")]
                 + [(f"faults[{i}].at_s", f.at_s) for i, f in enumerate(self.faults)])
        for key, t in times:
            if t is not None and t > self.duration_s:
                raise UserError(f"'{key}' = {t} exceeds 'duration_s' = {self.duration_s}")
        _check_presses(_timeline(self.driver_events), self.ego.engaged)

    def scenario(self) -> Scenario:
        return Scenario(**_fields(self, _TopLevel) | {"driver_events": _timeline(self.driver_events)},
                        grade_t_s=self.road.grade_t_s, grade=self.road.grade, noise=self.sensors.noise,
                        seed=self.sensors.seed, sensor_noise=SensorNoise(**_fields(self.sensors, SensorNoise)),
                        takeover=self.driver)


def parse(data: Mapping[str, Any], source: str) -> Scenario:
    """Validate a parsed TOML document; raise UserError("<source>: <reason naming the key>")."""
    try:
        return from_mapping(_File, data).scenario()
    except UserError as e:
        raise UserError(f"{source}: {e}") from None


def _builtin_dir():
    return resources.files("vehicle_sim") / "scenarios"


def builtin_names() -> list[str]:
    return sorted(p.name[:-5] for p in _builtin_dir().iterdir() if p.name.endswith(".toml"))


def table3_names() -> list[str]:
    """The built-ins that are the report's Table 3 rows: all but the sinusoidal lead of Fig. 20 and the
    calibration sessions' approach scenarios."""
    return [n for n in builtin_names() if not n.startswith(("lead-sinusoidal", "approach-"))]


def path_of(name_or_path: str | os.PathLike) -> Path:
    """The file of a built-in scenario by name, or the path given."""
    s = str(name_or_path)
    if s in builtin_names():
        return Path(str(_builtin_dir() / f"{s}.toml"))
    if s.endswith(".toml") or os.sep in s or Path(s).exists():
        return Path(s)
    raise UserError(f"unknown scenario '{s}'; run 'acc-hil scenarios' to list the built-ins, or give a .toml path")


def load(name_or_path: str | os.PathLike) -> Scenario:
    """A built-in scenario by name, or any TOML file by path."""
    path = path_of(name_or_path)
    return parse(read_toml(path), str(path))
