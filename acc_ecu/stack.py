"""The ACC stack: one pure step from :class:`EcuInputs` and state to :class:`EcuOutputs` and state.

The real-time ECU and the in-process SIL loop both call :meth:`AccStack.step`;
neither the bus nor the clock reaches in here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from acc_ecu.designs import Designs
from acc_ecu.lower import Actuation, LowerController
from acc_ecu.lower.simple_map import SimpleMap
from acc_ecu.modes import Engagement, step_engagement
from acc_ecu.params import EcuParams
from acc_ecu.perception.target import Target, select_target
from acc_ecu.signals import EcuInputs, EcuOutputs, FaultReason, Mode
from acc_ecu.upper import FollowState

@dataclass(frozen=True, slots=True)
class StackState:
    engagement: Engagement = Engagement()
    mode: Mode = Mode.OFF
    following: bool = False
    # Whose the upper controller's state is: the target it tracks and the design level it runs.
    target_id: int | None = None
    design_level: int | None = None
    take_over: bool = False
    upper: Any = None
    lower: Any = None
    a_des_mps2: float = 0.0
    held: bool = False


class AccStack:
    """``design_all_up_front``: the real-time ECU designs every time-gap level before its first tick."""

    def __init__(self, params: EcuParams, tick_s: float, design_all_up_front: bool = False):
        self.params, self.tick_s = params, tick_s
        self.lower: LowerController = SimpleMap(params.lower, tick_s)
        self.designs = Designs(params, tick_s, design_all_up_front)

    def initial_state(self) -> StackState:
        return StackState(lower=self.lower.initial_state())

    def step(self, inp: EcuInputs, s: StackState) -> tuple[EcuOutputs, StackState]:
        p = self.params
        d = inp.driver
        faulted = inp.fault != FaultReason.NONE
        eng = step_engagement(d, inp.speed_mps, faulted, s.engagement)
        # A fault while engaged asks the driver to take over until the inputs are back.
        take_over = faulted and (s.take_over or s.engagement.engaged)
        sp = p.spacing
        time_gap = min(sp.time_gap_max_s, max(sp.time_gap_min_s, d.time_gap_s)) if d.time_gap_s > 0.0 \
            else sp.default_time_gap_s
        desired_gap = time_gap * inp.speed_mps + sp.d0_m
        target = None if faulted else select_target(inp.radar, inp.camera, p.perception)

        def out(mode: Mode, act: Actuation, a_req: float = 0.0) -> EcuOutputs:
            return EcuOutputs(act.throttle_v, act.throttle_active, act.brake_bar, act.brake_active, mode,
                              target is not None, eng.set_speed_mps, time_gap, a_req, desired_gap,
                              inp.fault, inp.fault_source, take_over)

        reset_lower = self.lower.initial_state()
        if faulted or not d.main_switch or not eng.engaged:
            mode = Mode.FAULT if faulted else (Mode.STANDBY if d.main_switch else Mode.OFF)
            return out(mode, self.lower.idle()), StackState(eng, mode, take_over=take_over, lower=reset_lower)

        a_cruise = p.cruise.k_speed_per_s * (eng.set_speed_mps - inp.speed_mps)
        following, a_des, ustate, level = False, a_cruise, None, None
        if target is not None:
            level, ctrl = self.designs.get(time_gap)
            x = FollowState(desired_gap - target.gap_m, target.rel_speed_mps, inp.accel_mps2,
                            inp.speed_mps, target.gap_m, s.a_des_mps2, s.held)
            same = s.target_id == target.object_id and s.design_level == level
            ustate = s.upper if same else ctrl.initial_state()  # a new target or design starts afresh
            a_follow, ustate = ctrl.step(x, ustate)
            margin = p.cruise.mode_hysteresis_mps2 if s.following else -p.cruise.mode_hysteresis_mps2
            if a_follow < a_cruise + margin:
                following, a_des = True, a_follow
        a_des = min(p.limits.a_max_mps2, max(p.limits.a_min_mps2, a_des))
        mode = Mode.FOLLOW if following else Mode.CRUISE

        # While the brake holds the car or the driver's pedal overrides, the demand is passed on as
        # the last input, marked held: a rate-limited controller can ramp it up to drive off again,
        # and an estimator or a learner knows it did not act on the car.
        tid = None if target is None else target.object_id
        if following and self._stays_stopped(inp, target, a_des, s.mode):
            return out(Mode.STANDSTILL, self.lower.hold(), a_des), StackState(
                eng, Mode.STANDSTILL, following, tid, level, False, ustate, reset_lower, a_des, True)
        if d.accel_pedal_pct > p.modes.accel_pedal_override_pct:
            return out(mode, self.lower.idle(), a_des), StackState(
                eng, mode, following, tid, level, False, ustate, reset_lower, a_des, True)
        act, lstate = self.lower.step(a_des, inp.speed_mps, inp.accel_mps2, s.lower)
        return out(mode, act, a_des), StackState(eng, mode, following, tid, level, False, ustate, lstate, a_des)

    def _stays_stopped(self, inp: EcuInputs, target: Target, a_des: float, mode: Mode) -> bool:
        """Stop behind the lead, then hold until it drives off and the demand asks to follow.

        Speed noise around the stop threshold and the settling of the stop itself
        must not release the brake, hence the two different conditions.
        """
        m = self.params.modes
        if mode == Mode.STANDSTILL:
            return not (target.rel_speed_mps > m.lead_drives_off_mps and a_des > m.resume_accel_mps2)
        return inp.speed_mps < self.params.lower.standstill_speed_mps and a_des < 0.0
