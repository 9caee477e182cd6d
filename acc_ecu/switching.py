"""CCS/ACC switching: speed control or distance control [report: Switching logic between CCS and ACC].

Two criteria, as the report's Fig. 19 describes, with hysteresis so the choice
does not chatter at the desired gap:

- distance criterion: speed control hands over once the gap is below d_desire;
  distance control keeps the car until the gap has grown past
  L_desire = t_safety * d_desire (the elongation is removed again on the way out);
- velocity criterion: a lead faster than ego makes speed control safe even inside
  L_desire, so distance control hands back when it would still slow the car down
  although the lead pulls away, and speed control does not hand over while the lead
  is faster.

Two guards are ours. The approach criterion starts distance control before the gap
is down to d_desire when the distance controller already asks for less than speed
control (closing in from far away, where waiting for d_desire would mean braking
hard past it, or a lead accelerating more gently than speed control would). And
the velocity criterion acts once per close encounter: distance control entered
inside d_desire is not handed back by it again until the gap has recovered to
d_desire (or the target changed); otherwise a lead slightly faster than ego,
followed too closely, would make the two controllers take turns.
"""

from __future__ import annotations

from dataclasses import dataclass

from acc_ecu.params import SwitchingParams


@dataclass(frozen=True, slots=True)
class SwitchState:
    distance_control: bool = False
    velocity_armed: bool = True


@dataclass(frozen=True, slots=True)
class Situation:
    gap_m: float
    desired_gap_m: float
    rel_speed_mps: float  # lead minus ego: positive when the lead pulls away
    a_follow_mps2: float  # what distance control asks for
    a_cruise_mps2: float  # what speed control asks for


def step_switch(x: Situation, p: SwitchingParams, s: SwitchState) -> SwitchState:
    armed = s.velocity_armed or x.gap_m >= x.desired_gap_m
    lead_pulls_away = armed and x.rel_speed_mps > p.lead_faster_mps and x.a_follow_mps2 < 0.0
    if s.distance_control:
        if lead_pulls_away:
            return SwitchState(False, True)
        leave = x.gap_m > p.t_safety * x.desired_gap_m and x.a_follow_mps2 >= x.a_cruise_mps2
        return SwitchState(not leave, armed)
    if lead_pulls_away:
        return SwitchState(False, True)
    if x.gap_m < x.desired_gap_m:
        return SwitchState(True, False)
    return SwitchState(x.a_follow_mps2 < x.a_cruise_mps2 - p.approach_margin_mps2, armed)
