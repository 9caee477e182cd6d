"""The throttle loop's acceleration step response, as the fuzzy-PID session measures it.

An instrument on the bus in the ECU's place (like ``calibration.identify``'s relay node):
it decodes VEHICLE_STATE, runs the ECU's own lower controller
(:class:`acc_ecu.lower.accel.AccelerationController`: the a_des low-pass, the buffer-zone
switching, the fuzzy-PID throttle with its feed-forward) and sends ACC_THROTTLE and ACC_BRAKE
every tick, in SIL through the DBC codec. The demand is 0 for ``settle_s`` (the car holds its
speed, the PID trims the feed-forward's error), then steps by ``step_mps2``.

Measured on the car's true acceleration relative to its value just before the step a0:
rise time from 10 % to 90 % of the step, overshoot (peak beyond the step, as a fraction of
it), and IAE, the integral of |step - (a - a0)| from the step to the end. A response that
never reaches 90 % is given the whole hold time as its rise time.
"""

from __future__ import annotations

from dataclasses import dataclass

import can
import numpy as np

from acc_ecu.lower.accel import AccelerationController
from acc_ecu.params import EcuParams
from calibration.identify import experiment_scenario
from calibration.sil import lockstep
from dbc import Network
from vehicle_sim.node import SimNode
from vehicle_sim.vehicle import VehicleParams


@dataclass(frozen=True, kw_only=True)
class StepSpec:
    """One step experiment: operating speed, step size, phase lengths."""

    speed_kph: float
    step_mps2: float = 0.5
    settle_s: float = 5.0
    hold_s: float = 5.0
    noise: bool = False

    @property
    def label(self) -> str:
        return f"step {self.step_mps2:+g} m/s^2 at {self.speed_kph:g} km/h"


class StepNode:
    """The ECU's lower controller on the bus, driven by a step demand (``receive``/``tick`` like EcuNode)."""

    def __init__(self, network: Network, params: EcuParams, spec: StepSpec, tick_s: float):
        self.network, self.tx, self.spec = network, network.transmitter("ACC_ECU"), spec
        self.lower = AccelerationController(params, tick_s)
        self.state = self.lower.initial_state()
        self.speed_mps: float | None = None
        self.accel_mps2 = 0.0

    def receive(self, msg: can.Message, now_s: float) -> None:
        dec = self.network.decode(msg)  # an instrument: no supervision beyond the CRC
        if dec is not None and dec.name == "VEHICLE_STATE" and dec.ok:
            self.speed_mps, self.accel_mps2 = dec.signals["EgoSpeed"], dec.signals["LongAccel"]

    def tick(self, now_s: float, stamp: float = 0.0) -> list[can.Message]:
        if self.speed_mps is None:
            act = self.lower.idle(self.state)[0]
        else:
            a_des = self.spec.step_mps2 if now_s >= self.spec.settle_s - 1e-9 else 0.0
            act, self.state = self.lower.step(a_des, self.speed_mps, self.accel_mps2, self.state)
        return [self.tx.encode("ACC_THROTTLE", {"ThrottleActive": int(act.throttle_active),
                                                "ThrottleVoltage": act.throttle_v}, stamp),
                self.tx.encode("ACC_BRAKE", {"BrakeActive": int(act.brake_active), "EmergencyBrake": 0,
                                             "BrakePressure": act.brake_bar}, stamp)]


@dataclass(frozen=True, kw_only=True)
class StepResponse:
    rise_s: float
    overshoot: float  # fraction of the step
    iae_mps: float
    t_s: np.ndarray       # from the step on
    accel_mps2: np.ndarray  # a - a0


def response(t_s: np.ndarray, accel_mps2: np.ndarray, spec: StepSpec) -> StepResponse:
    """Rise time, overshoot and IAE of a recorded true acceleration (module docstring)."""
    before = (t_s >= spec.settle_s - 0.5) & (t_s < spec.settle_s)
    a0 = float(accel_mps2[before].mean())
    after = t_s >= spec.settle_s
    t, y = t_s[after] - spec.settle_s, (accel_mps2[after] - a0) / spec.step_mps2
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0

    def first(level: float) -> float | None:
        k = np.flatnonzero(y >= level)
        return float(t[k[0]]) if k.size else None

    t10, t90 = first(0.1), first(0.9)
    rise = spec.hold_s if t10 is None or t90 is None else t90 - t10
    return StepResponse(rise_s=rise, overshoot=max(0.0, float(y.max()) - 1.0),
                        iae_mps=float(np.sum(np.abs(1.0 - y)) * dt * abs(spec.step_mps2)),
                        t_s=t, accel_mps2=y * spec.step_mps2)


def run_step(spec: StepSpec, params: EcuParams, vehicle: VehicleParams, tick_s: float,
             network: Network) -> StepResponse:
    """The experiment in SIL on a straight flat road, ACC not engaged (the node drives the actuators)."""
    sc = experiment_scenario(spec.speed_kph / 3.6, spec.settle_s + spec.hold_s, spec.noise)
    sim = SimNode(network, sc, vehicle)
    lockstep(StepNode(network, params, spec, tick_s), sim, tick_s, 0.0)
    truth, _ = sim.truth()
    return response(truth["t_s"], truth["ego_accel_mps2"], spec)
