"""Approach from far: brake off a closing speed early and at a constant, comfortable rate (ours).

The report's distance controllers are linear about the desired gap. From far away, with a
large closing speed, they ask for acceleration until late and then for the -0.25 g limit,
and the gap undershoots: from 150 m onto a lead at 14 +/- 3 m/s (ego up to 29 m/s) it fell
to 11 m against 21 m desired (lqr), to 6 m with the AEB firing (mpc, robust); onto a lead
at a steady 14 m/s to 24 m against 26 m (lqr) and 8 m (mpc, robust). This bound plans the
approach instead. The room left is room = gap - d_desire, d_desire at ego's present speed:
it shrinks as ego slows, so the plan is conservative, and it does not depend on the lead's
speed, so a faster closing never allows more. A closing speed c is allowed up to

    c_allow = sqrt(2 a_app room) + c_margin - (a_prev + a_app)^2 / (2 j_max),

which braking at a_app from now on just brings down to c_margin at d_desire; the last term
is the closing speed still gained while the (jerk-limited) demand swings from a_prev down
to -a_app. The bound is the braking that keeps to that parabola plus a feedback on the
excess,

    a_bound = -min(a_app, (c - c_margin)^2 / (2 room)) + k (c_allow - c),

-a_app on the parabola and positive well inside it. Below c_margin there is no bound: in
steady following and when the lead pulls away the distance controllers keep their own
behaviour. The bound fades in over ``closing_fade_mps`` of closing speed above c_margin,
and out over the last ``fade_m`` of room, so that about the desired gap (a lead braking
while followed, noise) they keep it too. Everything is continuous in gap, speeds and
a_prev (room is floored and faded, not switched), so that taking the bound into the
demand cannot chatter. It still shapes moderate offsets: a car 12.5 m behind its gap and
accelerating at 2 m/s^2 is allowed only ~2.6 m/s of closing, since swinging the demand
down to -a_app takes time. The lead's acceleration is not used: the radar's relative
speed would have to be differentiated, and the feedback absorbs it.
"""

from __future__ import annotations

import math

from acc_ecu.params import ApproachParams


def bound_approach(a_follow_mps2: float, gap_m: float, rel_speed_mps: float, desired_gap_m: float,
                   a_prev_mps2: float, jerk_max_mps3: float, p: ApproachParams) -> float:
    """Distance control's demand with the approach bound applied; rel_speed is lead minus ego.

    a_prev is the last (jerk-limited) demand.
    """
    room = gap_m - desired_gap_m
    closing = max(-rel_speed_mps, 0.0)
    excess = closing - p.closing_margin_mps
    if not (excess > 0.0 and room > 0.0):  # also for a NaN relative speed
        return a_follow_mps2
    swing = max(a_prev_mps2 + p.decel_mps2, 0.0)
    allowed = math.sqrt(2.0 * p.decel_mps2 * room) + p.closing_margin_mps - swing * swing / (2.0 * jerk_max_mps3)
    bound = -min(p.decel_mps2, excess * excess / (2.0 * max(room, p.min_room_m))) + p.gain_per_s * (allowed - closing)
    weight = min(room / p.fade_m, 1.0) * min(excess / p.closing_fade_mps, 1.0)
    return a_follow_mps2 + weight * min(bound - a_follow_mps2, 0.0)
