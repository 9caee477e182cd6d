"""The ACC stack: one pure step from :class:`EcuInputs` and state to :class:`EcuOutputs` and state.

The real-time ECU and the in-process SIL loop both call :meth:`AccStack.step`;
neither the bus nor the clock reaches in here. Per tick: supervision verdict ->
engagement -> target -> safety layer (FCW/AEB) -> upper controller and CCS/ACC
switching -> comfort envelope and jerk limit -> stop & go -> lower controller.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from acc_ecu.approach import bound_approach
from acc_ecu.designs import Designs
from acc_ecu.lower import Actuation, LowerController
from acc_ecu.lower.accel import AccelerationController
from acc_ecu.modes import Engagement, step_engagement
from acc_ecu.params import EcuParams, ModeParams
from acc_ecu.perception.target import Target, select_target
from acc_ecu.safety import SafetyState, step_safety
from acc_ecu.signals import ENGAGED_MODES, EcuInputs, EcuOutputs, FaultReason, Mode
from acc_ecu.switching import Situation, SwitchState, step_switch
from acc_ecu.upper import FollowState


@dataclass(frozen=True, slots=True)
class StackState:
    engagement: Engagement = Engagement()
    mode: Mode = Mode.OFF
    switch: SwitchState = SwitchState()
    # Whose the upper controller's state is: the target it tracks and the design level it runs.
    target_id: int | None = None
    design_level: int | None = None
    take_over: bool = False
    upper: Any = None
    lower: Any = None
    a_des_mps2: float = 0.0  # the demand after the envelope and the jerk limit
    held: bool = False       # ... which did not act on the car (brake hold, pedal override, AEB)
    safety: SafetyState = SafetyState()
    stopped_s: float = 0.0      # how long the present standstill has lasted
    auto_resume: bool = True    # the lead drove off within modes.auto_resume_s of the stop
    resume_wanted: bool = False  # the driver pressed resume during this standstill
    holding: bool = False       # the brake holds the stopped car (kept through a fault)


class AccStack:
    """``design_all_up_front``: the real-time ECU designs every time-gap level before its first tick."""

    def __init__(self, params: EcuParams, tick_s: float, design_all_up_front: bool = False):
        self.params, self.tick_s = params, tick_s
        self.lower: LowerController = AccelerationController(params, tick_s)
        self.designs = Designs(params, tick_s, design_all_up_front)

    def set_params(self, params: EcuParams, designs: Designs | None = None) -> None:
        """Run on ``params`` from the next step (a calibration written while running); the lower controller's
        state carries over. ``designs``: upper-controller designs made for them, if they changed."""
        self.params = params
        self.lower = AccelerationController(params, self.tick_s)
        if designs is not None:
            self.designs = designs

    def initial_state(self) -> StackState:
        return StackState(lower=self.lower.initial_state())

    def step(self, inp: EcuInputs, s: StackState) -> tuple[EcuOutputs, StackState]:
        p, d, v = self.params, inp.driver, inp.speed_mps
        faulted = inp.fault != FaultReason.NONE
        eng = step_engagement(d, v, faulted, s.engagement)
        # A fault while engaged asks the driver to take over until the inputs are back.
        take_over = faulted and (s.take_over or s.engagement.engaged)
        sp = p.spacing
        time_gap = min(sp.time_gap_max_s, max(sp.time_gap_min_s, d.time_gap_s)) if d.time_gap_s > 0.0 \
            else sp.default_time_gap_s
        desired_gap = time_gap * v + sp.d0_m
        target = None if faulted else select_target(inp.radar, inp.camera, p.perception)
        stopped = v < p.modes.standstill_speed_mps
        override = d.accel_pedal_pct > p.modes.accel_pedal_override_pct

        def out(mode: Mode, act: Actuation, a_req: float = 0.0, fcw: bool = False, aeb: bool = False) -> EcuOutputs:
            return EcuOutputs(act.throttle_v, act.throttle_active, act.brake_bar, act.brake_active, mode,
                              target is not None, eng.set_speed_mps, time_gap, a_req, desired_gap,
                              inp.fault, inp.fault_source, take_over, fcw, aeb,
                              gap_m=target.gap_m if target is not None else 0.0,
                              rel_speed_mps=target.rel_speed_mps if target is not None else 0.0)

        if faulted:
            # Throttle off at once, the brake ramped out; a car stopped on the hold stays held.
            holding = s.holding and stopped and not override
            act, lstate = (self.lower.hold if holding else self.lower.handover)(s.lower)
            return out(Mode.FAULT, act), StackState(eng, Mode.FAULT, take_over=take_over, lower=lstate,
                                                     holding=holding)

        gap = None if target is None else target.gap_m
        rel = 0.0 if target is None else target.rel_speed_mps
        fcw, aeb, safety = step_safety(gap, rel, v, stopped, override, p.safety, self.tick_s, s.safety)

        def emergency(mode: Mode, base: StackState) -> tuple[EcuOutputs, StackState]:
            act, lstate = self.lower.step(-p.safety.aeb_decel_mps2, v, inp.accel_mps2, s.lower, emergency=True)
            return out(mode, act, -p.safety.aeb_decel_mps2, fcw, True), dataclasses.replace(
                base, lower=lstate, safety=safety, a_des_mps2=inp.accel_mps2, held=True)

        if not (d.main_switch and eng.engaged):
            mode = Mode.STANDBY if d.main_switch else Mode.OFF
            base = StackState(eng, mode, safety=safety)
            if aeb:
                return emergency(mode, base)
            act, lstate = self.lower.idle(s.lower)
            return out(mode, act, fcw=fcw), dataclasses.replace(base, lower=lstate)

        # Speed control (CCS) and distance control (ACC), and the CCS/ACC switching between them.
        a_cruise = p.cruise.k_speed_per_s * (eng.set_speed_mps - v)
        # The jerk limit starts from the car on engaging; after emergency braking a_des_mps2 is the car's too.
        a_prev = s.a_des_mps2 if s.mode in ENGAGED_MODES else inp.accel_mps2
        lim = p.limits
        switch, ustate, level, tid, a_target = SwitchState(), None, None, None, a_cruise
        if target is not None:
            tid = target.object_id
            level, ctrl = self.designs.get(time_gap)
            x = FollowState(desired_gap - target.gap_m, target.rel_speed_mps, inp.accel_mps2, v, target.gap_m,
                            a_prev, s.held)
            same_target = s.target_id == tid
            ustate = s.upper if same_target and s.design_level == level else ctrl.initial_state()
            a_follow, ustate = ctrl.step(x, ustate)
            a_follow = bound_approach(a_follow, target.gap_m, target.rel_speed_mps, desired_gap, a_prev,
                                      lim.jerk_max_mps3, p.approach)
            prev_switch = s.switch if same_target else SwitchState(s.switch.distance_control)
            switch = step_switch(Situation(target.gap_m, desired_gap, target.rel_speed_mps, a_follow, a_cruise,
                                           a_prev, stopped),
                                 p.switching, prev_switch)
            if switch.distance_control:
                a_target = min(a_follow, a_cruise, self._stop_demand(target, v))  # never above the set speed
            elif switch.lead_pulls_away:
                a_target = min(a_cruise, 0.0)  # hold speed while the faster lead opens the gap
        a_target = min(lim.a_max_mps2, max(lim.a_min_mps2, a_target))
        jerk_step = lim.jerk_max_mps3 * self.tick_s
        a_des = a_prev + min(jerk_step, max(-jerk_step, a_target - a_prev))
        mode = Mode.FOLLOW if switch.distance_control else Mode.CRUISE
        base = StackState(eng, mode, switch, tid, level, False, ustate, None, a_des, False, safety)

        if aeb:
            return emergency(mode, base)
        if self._stays_stopped(target, a_des, stopped, mode, eng, s):
            act, lstate = self.lower.hold(s.lower)
            m, first = p.modes, s.mode is not Mode.STANDSTILL
            stopped_s = 0.0 if first else s.stopped_s + self.tick_s
            # Whether the stop was short is decided while the lead still stands.
            auto = first or (s.auto_resume if _lead_going(target, m) else stopped_s <= m.auto_resume_s)
            wanted = (not first and s.resume_wanted) or eng.resume_request
            return out(Mode.STANDSTILL, act, a_des, fcw), StackState(
                eng, Mode.STANDSTILL, switch, tid, level, False, ustate, lstate, a_des, True, safety,
                stopped_s, auto, wanted, True)
        if override:
            act, lstate = self.lower.idle(s.lower)
            return out(mode, act, a_des, fcw), dataclasses.replace(base, lower=lstate, held=True)
        act, lstate = self.lower.step(a_des, v, inp.accel_mps2, s.lower)
        return out(mode, act, a_des, fcw), dataclasses.replace(base, lower=lstate)

    def _stop_demand(self, target: Target, v: float) -> float:
        """Behind a stopped lead at crawling speed, stop at d0: a linear controller only creeps up."""
        m = self.params.modes
        if v >= m.stop_speed_mps or v + target.rel_speed_mps > m.lead_drives_off_mps:
            return math.inf
        room = max(target.gap_m - self.params.spacing.d0_m, 0.5)
        return -max(m.stop_decel_mps2, v * v / (2.0 * room))

    def _stays_stopped(self, target: Target | None, a_des: float, stopped: bool, mode: Mode, eng: Engagement,
                       s: StackState) -> bool:
        """Stop behind the lead, then hold until it drives off and the demand asks to go.

        Speed noise around the stop threshold and the settling of the stop itself
        must not release the brake, hence the two different conditions. After a
        stop longer than ``modes.auto_resume_s`` the driver's resume is needed too.
        """
        m = self.params.modes
        if s.mode is not Mode.STANDSTILL:
            return mode is Mode.FOLLOW and stopped and a_des < 0.0
        go = _lead_going(target, m) and a_des > m.resume_accel_mps2
        return not (go and (s.auto_resume or s.resume_wanted or eng.resume_request))


def _lead_going(target: Target | None, m: ModeParams) -> bool:
    """The lead pulls away (or is gone: nothing ahead any more)."""
    return target is None or target.rel_speed_mps > m.lead_drives_off_mps
