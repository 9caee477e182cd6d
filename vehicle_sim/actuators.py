"""The car's side of the ECU interface: what powertrain and brake do with ACC_THROTTLE and ACC_BRAKE.

Both frames are supervised as the ECU supervises its inputs (:mod:`dbc.e2e`: CRC,
counter sequence, ranges, timeout), and the interface does what real ones do
when in doubt:

- **brake over throttle**: while a brake pressure is requested the throttle is
  held at idle, whatever ACC_THROTTLE says;
- a comfort brake request (EmergencyBrake = 0) is capped at ``comfort_brake_max_bar``;
- **fallback** when either frame is lost or invalid: throttle to idle and the
  ACC brake request ramped out from where it was, both channels together, until
  both are valid again. (A car on ACC brake behind a stopped lead is not
  dropped at once; the take-over request goes to the driver.)

Clock: :meth:`plan` is called once per integration call with the supervision
time, and says from which simulated time on the fallback applies, so the
per-millisecond integration loop only compares two floats.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from dbc import Decoded, Network
from dbc.e2e import InputMonitor, Reason, SupervisionParams, Validity
from hilbase.params import param

FRAMES = ("ACC_THROTTLE", "ACC_BRAKE")


@dataclass(frozen=True)
class ActuatorParams:
    """The actuator interface's supervision of the ECU's commands (a vehicle file's ``[actuators]``)."""

    supervision: SupervisionParams = field(default_factory=SupervisionParams)
    fallback_brake_ramp_bar_per_s: float = param(20.0, 1.0, 1000.0, "bar/s",
                                                 "on fallback the ACC brake request is ramped out at this rate")
    comfort_brake_max_bar: float = param(100.0, 10.0, 250.0, "bar",
                                         "a brake request without the EmergencyBrake flag is capped here")
    brake_over_throttle_bar: float = param(0.5, 0.0, 10.0, "bar",
                                           "a brake request above this holds the throttle at idle")


@dataclass(frozen=True, slots=True)
class ActuatorEvent:
    """The interface entered (``fallback``) or left the fallback at simulated time ``t_s``."""

    t_s: float
    fallback: bool
    reason: str


class ActuatorInterface:
    def __init__(self, network: Network, p: ActuatorParams, throttle_closed_v: float):
        self.p, self.closed_v = p, throttle_closed_v
        self.monitors = {n: InputMonitor(n, network.cycle_time_s(n), p.supervision) for n in FRAMES}
        self.fallback = True            # nothing commanded yet: idle, no brake
        self.ever_commanded = False
        self.events: list[ActuatorEvent] = []
        self.clamped_frames = 0
        self._normal = (throttle_closed_v, 0.0)
        self._fallback_from_s = math.inf
        self._ramp_from: tuple[float, float] | None = None  # (t_s, bar) where the ramp-out started

    def receive(self, dec: Decoded, now_s: float) -> None:
        check = self.monitors[dec.name].on_frame(dec, now_s)
        if check.usable and dec.name == "ACC_BRAKE" and not dec.signals["EmergencyBrake"] \
                and dec.signals["BrakePressure"] > self.p.comfort_brake_max_bar:
            self.clamped_frames += 1

    def _command(self) -> tuple[float, float]:
        thr, brk = self.monitors["ACC_THROTTLE"].value, self.monitors["ACC_BRAKE"].value
        throttle = thr["ThrottleVoltage"] if thr["ThrottleActive"] else self.closed_v
        brake = brk["BrakePressure"] if brk["BrakeActive"] else 0.0
        if not brk["EmergencyBrake"]:
            brake = min(brake, self.p.comfort_brake_max_bar)
        if brake > self.p.brake_over_throttle_bar:
            throttle = self.closed_v
        return throttle, brake

    def plan(self, t_s: float, sup_s: float, sup_end_s: float) -> None:
        """Judge both frames at supervision time ``sup_s`` (simulated time ``t_s``) for the steps up to the
        supervision time ``sup_end_s``; supervision time runs with simulated time until it reaches it."""
        verdicts = {n: m.evaluate(sup_s) for n, m in self.monitors.items()}
        bad = [(n, r) for n, (v, r) in verdicts.items() if v in (Validity.INVALID, Validity.MISSING)]
        if bad and (self.ever_commanded or any(v is Validity.INVALID for v, _ in verdicts.values())):
            self._enter_fallback(t_s, f"{bad[0][0]} {bad[0][1].value}")
            return
        if bad:
            return  # not commanded yet: stay idle
        if self.fallback and not all(v is Validity.VALID for v, _ in verdicts.values()):
            return  # leave the fallback only once both are fully valid again
        if self.fallback:
            self.fallback = False
            self._ramp_from = None
            if self.ever_commanded:
                self.events.append(ActuatorEvent(t_s, False, Reason.NONE.value))
            self.ever_commanded = True
        self._normal = self._command()
        # Where the older of the two values times out, in simulated time, if within these steps.
        expiry = min(m.value_t_s + m.timeout_s for m in self.monitors.values())
        self._fallback_from_s = t_s + (expiry - sup_s) if expiry < sup_end_s else math.inf

    def _enter_fallback(self, t_s: float, reason: str) -> None:
        if not self.fallback:
            self.fallback = True
            self.events.append(ActuatorEvent(t_s, True, reason))
            self._ramp_from = (t_s, self._normal[1])
        self._fallback_from_s = -math.inf

    def command(self, t_s: float) -> tuple[float, float]:
        """(throttle V, brake bar) at simulated time ``t_s``, within the steps :meth:`plan` was made for."""
        if t_s <= self._fallback_from_s:
            return self._normal
        if not self.fallback:  # a value timed out during these steps
            self.fallback = True
            self.events.append(ActuatorEvent(t_s, True, "timeout"))
            self._ramp_from = (t_s, self._normal[1])
        if self._ramp_from is None:
            return self.closed_v, 0.0
        t0, bar0 = self._ramp_from
        return self.closed_v, max(0.0, bar0 - self.p.fallback_brake_ramp_bar_per_s * (t_s - t0))

    def summary(self) -> dict:
        return {"checks": {n: m.checks_json() for n, m in self.monitors.items()},
                "fallbacks": [{"t_s": e.t_s, "fallback": e.fallback, "reason": e.reason} for e in self.events],
                "clamped_frames": self.clamped_frames}
