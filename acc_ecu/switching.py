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
is down to d_desire when distance control (with its approach bound, approach.py) asks
for approach_margin less than speed control: closing in from far, waiting for d_desire
would mean braking hard past it, and behind a lead that accelerates more gently than
speed control would, speed control would overshoot the gap. Beyond L_desire it has to
ask for less than the present demand as well: a design that limits its own jerk (mpc)
asks for less than speed control on engaging far behind a lead only because both ramp
up, and took over at once to hand back 2.4 s later. Both thresholds stay below the way
out (a_follow >= a_cruise), so the hysteresis holds. And
the velocity criterion acts once per close encounter: distance control entered
inside d_desire is not handed back by it again until the gap has recovered to
d_desire (or the target changed); otherwise a lead slightly faster than ego,
followed too closely, would make the two controllers take turns.

The velocity criterion acts inside L_desire only (beyond it speed control is safe by the
distance criterion alone), and holds on while the lead is faster at all and distance
control asks for less than approach_margin: noise about lead_faster_mps or about a
demand of 0 would otherwise flap the mode every tick.

While the velocity criterion holds speed control inside the gap distance control wants,
speed control does not accelerate (the stack caps it at 0): the report calls
accelerating safe there, but on a cut-in 3 m/s faster, 8 m ahead, speed control
accelerated at up to 1.9 m/s^2 toward the set speed and distance control then had to
brake at 1.9 m/s^2 to open the gap. Holding speed lets the lead open the gap, and
distance control takes over without a jump when its demand comes up through 0; the
report's vehicle test shows the acceleration "around 0" in this scenario.
"""

from __future__ import annotations

from dataclasses import dataclass

from acc_ecu.params import SwitchingParams


@dataclass(frozen=True, slots=True)
class SwitchState:
    distance_control: bool = False
    velocity_armed: bool = True
    lead_pulls_away: bool = False  # speed control by the velocity criterion, inside the gap distance control wants


@dataclass(frozen=True, slots=True)
class Situation:
    gap_m: float
    desired_gap_m: float
    rel_speed_mps: float  # lead minus ego: positive when the lead pulls away
    a_follow_mps2: float  # what distance control asks for
    a_cruise_mps2: float  # what speed control asks for
    a_prev_mps2: float  # the demand of the last tick (after the jerk limit)
    stopped: bool  # a stopped car cannot be slowed down: no velocity criterion


def step_switch(x: Situation, p: SwitchingParams, s: SwitchState) -> SwitchState:
    armed = s.velocity_armed or x.gap_m >= x.desired_gap_m
    inside = x.gap_m <= p.t_safety * x.desired_gap_m
    if s.lead_pulls_away:  # holding on: hysteresis in both criteria, or noise about them would flap the mode
        lead_pulls_away = x.rel_speed_mps > 0.0 and x.a_follow_mps2 < p.approach_margin_mps2
    else:
        lead_pulls_away = armed and x.rel_speed_mps > p.lead_faster_mps and x.a_follow_mps2 < 0.0
    if lead_pulls_away and inside and not x.stopped:
        return SwitchState(False, True, True)
    if s.distance_control:
        leave = not inside and x.a_follow_mps2 >= x.a_cruise_mps2
        return SwitchState(not leave, armed)
    if x.gap_m < x.desired_gap_m:
        return SwitchState(True, False)
    a_cruise = x.a_cruise_mps2
    if not inside:
        a_cruise = min(a_cruise, x.a_prev_mps2)  # far: only asking to come down from the present demand
    return SwitchState(x.a_follow_mps2 < a_cruise - p.approach_margin_mps2, armed)
