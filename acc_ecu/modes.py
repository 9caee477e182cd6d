"""Driver engagement and the ACC mode: OFF, STANDBY, CRUISE, FOLLOW, STANDSTILL, FAULT.

Buttons act on their rising edge, as momentary switches do. Set engages at the
driver's requested set speed (or the current speed if none is requested); resume
re-engages at the last set speed (and, at a stop, tells the standstill hold the
driver wants to go); cancel and the brake pedal disengage. Whether ACC controls
speed or distance is decided in :mod:`acc_ecu.switching`.
"""

from __future__ import annotations

from dataclasses import dataclass

from acc_ecu.signals import DriverInputs


@dataclass(frozen=True, slots=True)
class Engagement:
    engaged: bool = False
    set_speed_mps: float = 0.0
    set_pressed: bool = False
    resume_pressed: bool = False
    cancel_pressed: bool = False
    resume_request: bool = False  # resume pressed this tick (its rising edge)


def step_engagement(d: DriverInputs, speed_mps: float, faulted: bool, s: Engagement) -> Engagement:
    """Next engagement state from this tick's driver inputs.

    While faulted the ECU is not operational and latches no button: a press that
    began during start-up (inputs still arriving) counts once the inputs are there.
    """
    if faulted:
        return Engagement(False, s.set_speed_mps)
    set_edge = d.set_button and not s.set_pressed
    resume_edge = d.resume_button and not s.resume_pressed
    cancel_edge = d.cancel_button and not s.cancel_pressed
    engaged, set_speed = s.engaged, s.set_speed_mps
    if not d.main_switch or cancel_edge or d.brake_pedal:
        engaged = False
    elif set_edge:
        engaged = True
        set_speed = d.set_speed_request_mps if d.set_speed_request_mps > 0.0 else speed_mps
    elif resume_edge and set_speed > 0.0:
        engaged = True
    if engaged and d.set_speed_request_mps > 0.0:
        set_speed = d.set_speed_request_mps  # the HMI's set-speed changes while engaged
    return Engagement(engaged, set_speed, d.set_button, d.resume_button, d.cancel_button,
                      resume_edge and engaged)
