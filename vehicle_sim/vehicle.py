"""Longitudinal vehicle dynamics: one pure step per integration interval.

Forces: powertrain (throttle voltage -> pedal fraction -> traction force limited by
grip and power, less the engine's drag at closed throttle, after a dead time and
through a first-order lag), brake (pressure command -> line
pressure through a lag -> force), aerodynamic drag, rolling resistance and grade.
The car does not roll backwards: at a stop, resistance and brake hold it until the
drive force overcomes them. Semi-implicit Euler at 1 ms is far inside the
fastest time constant here (tens of ms), so nothing fancier is needed.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import NamedTuple

from hilbase import params as hparams
from hilbase.errors import UserError
from hilbase.params import param
from vehicle_sim.actuators import ActuatorParams

G_MPS2 = 9.80665


@dataclass(frozen=True)
class VehicleParams:
    """A mid-size passenger car; override with a vehicle TOML file."""

    name: str = "midsize-sedan"
    mass_kg: float = param(1500.0, 500.0, 5000.0, "kg", "mass with driver")
    cda_m2: float = param(0.66, 0.1, 3.0, "m^2", "drag coefficient times frontal area")
    air_density_kgpm3: float = param(1.2, 0.9, 1.4, "kg/m^3", "air density")
    rolling_coeff: float = param(0.012, 0.0, 0.05, "-", "rolling resistance coefficient")
    drive_force_max_n: float = param(6000.0, 500.0, 30000.0, "N", "traction limit at full throttle")
    drive_power_max_w: float = param(90e3, 10e3, 500e3, "W", "engine power at the wheels")
    powertrain_lag_s: float = param(0.25, 0.01, 2.0, "s", "throttle-to-force time constant")
    powertrain_delay_s: float = param(0.1, 0.0, 0.5, "s",
                                      "throttle-to-force dead time (intake filling, combustion, driveline)")
    engine_brake_force_n: float = param(700.0, 0.0, 5000.0, "N",
                                        "drag of the engine at closed throttle (pumping, friction), less as the "
                                        "pedal opens, fading out below engine_brake_fade_mps (clutch, converter)")
    engine_brake_fade_mps: float = param(3.0, 0.1, 10.0, "m/s", "engine braking fades out below this speed")
    throttle_v_closed: float = param(0.5, 0.0, 2.0, "V", "sensor voltage at 0 % pedal")
    throttle_v_open: float = param(4.5, 3.0, 5.0, "V", "sensor voltage at 100 % pedal")
    brake_force_per_bar_n: float = param(100.0, 10.0, 500.0, "N/bar", "brake force per bar")
    brake_lag_s: float = param(0.08, 0.01, 1.0, "s", "pressure build-up time constant")
    brake_pressure_max_bar: float = param(160.0, 10.0, 250.0, "bar", "largest line pressure")
    driver_brake_bar: float = param(60.0, 0.0, 200.0, "bar", "pressure when the driver presses the pedal")
    length_m: float = param(4.7, 2.0, 20.0, "m", "body length (for the world, not the dynamics)")
    actuators: ActuatorParams = field(default_factory=ActuatorParams)


class VehicleState(NamedTuple):
    """A NamedTuple, not a dataclass: one is made every millisecond and tuples build fastest."""

    x_m: float = 0.0
    v_mps: float = 0.0
    a_mps2: float = 0.0
    drive_force_n: float = 0.0
    brake_bar: float = 0.0


class Command(NamedTuple):
    """Actuator demand at the vehicle: what the ECU asked for, merged with the driver's pedals."""

    throttle_v: float = 0.0
    brake_bar: float = 0.0


class Vehicle:
    """Precomputes the constants of :class:`VehicleParams` for a fast step."""

    def __init__(self, p: VehicleParams, dt_s: float):
        self.p, self.dt_s = p, dt_s
        self._k_drag = 0.5 * p.air_density_kgpm3 * p.cda_m2
        self._a_pt = min(1.0, dt_s / p.powertrain_lag_s)
        self._a_br = min(1.0, dt_s / p.brake_lag_s)
        self._v_span = p.throttle_v_open - p.throttle_v_closed

    def step(self, s: VehicleState, cmd: Command, grade: float) -> VehicleState:
        p, dt = self.p, self.dt_s
        frac = (cmd.throttle_v - p.throttle_v_closed) / self._v_span
        frac = 0.0 if frac < 0.0 else (1.0 if frac > 1.0 else frac)
        fade = s.v_mps / p.engine_brake_fade_mps if s.v_mps < p.engine_brake_fade_mps else 1.0
        f_cmd = frac * min(p.drive_force_max_n, p.drive_power_max_w / max(s.v_mps, 1.0)) \
            - (1.0 - frac) * p.engine_brake_force_n * fade
        drive = s.drive_force_n + (f_cmd - s.drive_force_n) * self._a_pt
        bar_cmd = min(max(cmd.brake_bar, 0.0), p.brake_pressure_max_bar)
        bar = s.brake_bar + (bar_cmd - s.brake_bar) * self._a_br
        theta = math.atan(grade)
        f_grade = p.mass_kg * G_MPS2 * math.sin(theta)
        f_roll = p.rolling_coeff * p.mass_kg * G_MPS2 * math.cos(theta)
        f_brake = bar * p.brake_force_per_bar_n
        v = s.v_mps
        if v > 0.0:
            a = (drive - self._k_drag * v * v - f_roll - f_brake - f_grade) / p.mass_kg
            v_next = v + a * dt
            if v_next < 0.0:  # stopped inside this step: no reversing
                v_next, a = 0.0, -v / dt
        else:
            net = drive - f_grade
            resist = f_roll + f_brake
            a = (net - resist) / p.mass_kg if net > resist else 0.0
            v_next = max(0.0, a * dt)
        x = s.x_m + 0.5 * (v + v_next) * dt
        return VehicleState(x, v_next, a, drive, bar)


class DeadTime:
    """A delay line of whole integration steps: the powertrain's dead time.

    Kept outside :meth:`Vehicle.step` so that step stays a pure function of a small
    state; the simulator node owns the line, as it owns the command it feeds.
    """

    def __init__(self, delay_s: float, dt_s: float, initial: float):
        self._line = [initial] * max(1, int(round(delay_s / dt_s)) + 1)
        self._k = 0

    def push(self, x: float) -> float:
        """Put this step's input in, take out the one from ``delay_s`` ago."""
        line, k = self._line, self._k
        line[k] = x
        k = self._k = (k + 1) % len(line)
        return line[k]


def builtin_vehicle_names() -> list[str]:
    return sorted(p.name[:-5] for p in (resources.files("vehicle_sim") / "vehicles").iterdir()
                  if p.name.endswith(".toml"))


def load_vehicle(name_or_path: str | os.PathLike | None) -> VehicleParams:
    """Defaults, a built-in vehicle by name, or a vehicle TOML file."""
    if name_or_path is None:
        return VehicleParams()
    s = str(name_or_path)
    if s in builtin_vehicle_names():
        s = str(resources.files("vehicle_sim") / "vehicles" / f"{s}.toml")
    elif not (s.endswith(".toml") or Path(s).exists()):
        raise UserError(f"unknown vehicle '{s}'; built-ins: {', '.join(builtin_vehicle_names())}")
    return hparams.load(VehicleParams, s)
