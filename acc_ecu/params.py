"""Every calibratable ECU parameter, declared once: default, range, unit, doc.

Values the report gives are marked [report]; the rest are our choices, plausible
for a mid-size passenger car, and all can be overridden from a TOML file whose
tables mirror these dataclasses (``acc-hil params`` prints them all as such a file).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from acc_ecu.plausibility import PlausibilityParams
from dbc.e2e import SupervisionParams
from hilbase import params as hparams
from hilbase.params import param

G_MPS2 = 9.80665
ROLLING_MIN_SPEED_MPS = 0.05  # below this the car is taken as stopped: no rolling resistance acts


@dataclass(frozen=True)
class SpacingParams:
    """Constant time-gap spacing d_des = tau_h * v + d0 [report eq. 8]."""

    d0_m: float = param(5.0, 1.0, 20.0, "m", "standstill distance d0")
    default_time_gap_s: float = param(1.5, 0.8, 3.0, "s", "tau_h until the driver's setting arrives")
    time_gap_min_s: float = param(0.8, 0.8, 3.0, "s", "shortest time gap accepted (ISO 15622: 0.8 s)")
    time_gap_max_s: float = param(3.0, 0.8, 5.0, "s", "longest time gap accepted")
    design_time_gap_step_s: float = param(0.5, 0.05, 1.0, "s",
                                          "controllers are designed for time gaps on this grid (a few distance "
                                          "settings, as production ACC offers); the desired gap uses the exact one")

    def check(self) -> None:
        from hilbase.errors import UserError
        if not self.time_gap_min_s <= self.default_time_gap_s <= self.time_gap_max_s:
            raise UserError("'spacing.default_time_gap_s' must lie within [time_gap_min_s, time_gap_max_s]")


@dataclass(frozen=True)
class PlantParams:
    """The design model of eq. 9: a_f = K_L / (T_L s + 1) a_des, lower controller plus vehicle."""

    k_l: float = param(1.0, 0.5, 1.5, "-", "gain K_L from desired to actual acceleration")
    t_l_s: float = param(0.45, 0.05, 2.0, "s", "lag T_L from desired to actual acceleration")


@dataclass(frozen=True)
class LqrParams:
    """Weights Q = diag(q1, q2, q3), R = r of eq. 22 (d_err, v_rel, a_f; u = a_des)."""

    q_d_err: float = param(1.0, 0.0, 1e4, "1/m^2", "weight on distance error")
    q_v_rel: float = param(4.0, 0.0, 1e4, "s^2/m^2", "weight on relative speed")
    q_a_f: float = param(1.0, 0.0, 1e4, "s^4/m^2", "weight on own acceleration (comfort)")
    r: float = param(8.0, 1e-4, 1e4, "s^4/m^2", "weight on desired acceleration")

    def q_matrix(self):
        """Q = diag(q1, q2, q3) of eq. 22, as the designs want it."""
        import numpy as np
        return np.diag([self.q_d_err, self.q_v_rel, self.q_a_f])


@dataclass(frozen=True)
class PidParams:
    """PID on distance error and relative speed [report: PID Controller]; the report gives no gains.

    Ours are placed on the eq. 13 model (K_L 1, T_L 0.45 s, tau_h 1.5 s): closed-loop poles
    -0.95 +/- 0.93j, -0.27 and a slow integral pole -0.05, all damped 0.7 or more, and kp, kv
    close to the LQR's distance and relative-speed gains (0.35, 0.83) without its a_f feedback.
    """

    kp_per_s2: float = param(0.25, 0.0, 5.0, "1/s^2", "desired acceleration per metre of distance error")
    kv_per_s: float = param(0.7, 0.0, 10.0, "1/s", "desired acceleration per m/s of relative speed (the gap's rate)")
    ki_per_s3: float = param(0.01, 0.0, 1.0, "1/s^3",
                             "integral gain on distance error; small, it only trims lower-loop offsets")
    integral_max_mps2: float = param(0.5, 0.0, 2.5, "m/s^2",
                                     "bound on the integral term: about the offset a 5 % grade leaves")
    integral_band_m: float = param(1.0, 0.0, 20.0, "m",
                                   "integrate only inside this distance error: a closing manoeuvre is P and D work")


@dataclass(frozen=True)
class LqgParams:
    """LQR on Kalman-filtered states [report: Kalman Filter, eqs. 25-30].

    Measurement noise R (eq. 27) is per ECU sample; process noise Q_K (eq. 26) is
    the unmodelled rate of each state, taken as constant over a tick: Q_K = diag((sigma * tick)^2).
    """

    meas_d_err_m: float = param(0.1, 1e-3, 10.0, "m",
                                "d_err measurement sigma: the radar range's 0.1 m (speed noise times tau_h adds 0.03)")
    meas_v_rel_mps: float = param(0.05, 1e-3, 5.0, "m/s", "v_rel measurement sigma: the radar range rate's")
    meas_a_f_mps2: float = param(0.05, 1e-3, 5.0, "m/s^2", "a_f measurement sigma: the acceleration sensor's")
    proc_d_err_mps: float = param(0.05, 1e-4, 10.0, "m/s",
                                  "unmodelled d_err rate (the model's d_err rate is exact kinematics, so small)")
    proc_v_rel_mps2: float = param(1.0, 1e-4, 10.0, "m/s^2",
                                   "unmodelled v_rel rate: the lead's acceleration (eq. 13's w, unknown to the ECU)")
    proc_a_f_mps3: float = param(2.0, 1e-4, 50.0, "m/s^3",
                                 "unmodelled a_f rate: the car and lower controller are not exactly K_L/(T_L s+1)")


@dataclass(frozen=True)
class AlqgParams:
    """Time-varying LQG: phase-plane regions, weight boxes, coordinate descent [eqs. 31-34].

    Every weight box is [lo, hi] times the lqr weight (the nominal design), at one of four
    levels chosen per region by the report's rules (table in acc_ecu/upper/alqg.py). The
    gain depends only on the ratios Q/R, so the other levels' boxes are kept clear of the
    nominal one (lower_hi <= nominal_lo, higher_lo >= nominal_hi): a rule's ratio then stays
    on its side of nominal whatever R the descent picks, which could otherwise undo it.
    """

    d_err_band_m: float = param(2.0, 0.2, 20.0, "m",
                                "|d_err| within this: the gap is about right (rows #7-#9); beyond: too close "
                                "(#4-#6) or too far (#1-#3); 6 % of d_des at 20 m/s")
    v_rel_band_mps: float = param(1.0, 0.1, 10.0, "m/s",
                                  "|v_rel| within this: no relative speed (#2, #5, #8); beyond: lead faster "
                                  "(#1, #7, #4) or closing (#3, #9, #6)")
    dead_zone_m: float = param(0.3, 0.0, 5.0, "m",
                               "delta: |d_err| below this inside #8 is the dead zone (about 3 sigma of "
                               "the radar range noise)")
    sum_min_fraction: float = param(0.75, 0.0, 1.0, "-",
                                    "C of eq. 32 as a fraction of the lqr weights' sum: Q1+Q2+Q3+R >= C "
                                    "keeps the descent off the boxes' low corners")
    horizon_s: float = param(6.0, 0.1, 20.0, "s",
                             "N of eq. 31, in seconds: 'finite yet long enough', three times the slowest "
                             "nominal closed-loop time constant (2 s), so a transient has settled within it")
    grid_points: int = param(4, 2, 6, "-",
                             "log-spaced points per weight in each box: n^4 dlqr designs for each of the 5 "
                             "distinct boxes at start-up (about 0.2 s per box at 4)")
    max_sweeps: int = param(3, 1, 20, "-", "coordinate-descent sweeps per tick (eq. 34); stops early when one "
                                           "changes nothing")
    switch_time_constant_s: float = param(0.5, 0.01, 5.0, "s",
                                          "first-order low-pass on the gain, so a region change moves u smoothly: "
                                          "about T_L, no faster than the car follows anyway")
    lowest_lo: float = param(0.02, 1e-3, 100.0, "-", "'lowest' level box, lower factor (#6's Q3)")
    lowest_hi: float = param(0.1, 1e-3, 100.0, "-", "'lowest' level box, upper factor")
    lower_lo: float = param(0.25, 1e-3, 100.0, "-", "'lower' level box, lower factor (Q1, Q2 in the safe regions)")
    lower_hi: float = param(0.5, 1e-3, 100.0, "-", "'lower' level box, upper factor")
    nominal_lo: float = param(0.7, 1e-3, 100.0, "-", "'nominal' level box, lower factor")
    nominal_hi: float = param(1.4, 1e-3, 100.0, "-", "'nominal' level box, upper factor")
    higher_lo: float = param(2.5, 1e-3, 100.0, "-", "'higher' level box, lower factor (#8's Q3, the dead zone's R)")
    higher_hi: float = param(10.0, 1e-3, 100.0, "-", "'higher' level box, upper factor")
    estimator: bool = param(True, doc="estimate the state with the lqg Kalman filter (the report's ALQG); false: "
                                      "the measured state, as lqr has it")
    # How strongly each phase-plane region's rule acts: its weight boxes are the level boxes above with every
    # factor raised to this power (1: the rule as declared; 0: the box shrinks to the nominal point, the rule off).
    r1_strength: float = param(1.0, 0.0, 2.0, "-", "region #1's rule (too far, lead faster)")
    r2_strength: float = param(1.0, 0.0, 2.0, "-", "region #2's rule (too far, level)")
    r3_strength: float = param(1.0, 0.0, 2.0, "-", "region #3's rule (too far, closing)")
    r4_strength: float = param(1.0, 0.0, 2.0, "-", "region #4's rule (too close, lead faster)")
    r5_strength: float = param(1.0, 0.0, 2.0, "-", "region #5's rule (too close, level)")
    r6_strength: float = param(1.0, 0.0, 2.0, "-", "region #6's rule (too close, closing)")
    r7_strength: float = param(1.0, 0.0, 2.0, "-", "region #7's rule (about right, lead faster)")
    r8_strength: float = param(1.0, 0.0, 2.0, "-", "region #8's rule (about right, level: steady state)")
    r9_strength: float = param(1.0, 0.0, 2.0, "-", "region #9's rule (about right, closing)")
    dead_zone_strength: float = param(1.0, 0.0, 2.0, "-", "the dead zone's rule")

    def check(self) -> None:
        """Each level's box must be a box, and 'lower'/'higher' no nearer than touching 'nominal', as said above.

        A box may shrink to a point (lo = hi). With every region's strength 0 (or every level at the
        point 1) and no estimator, ALQG is LQR exactly: the calibration's alqg session starts there.
        """
        from hilbase.errors import UserError
        for a, b in (("lowest_lo", "lowest_hi"), ("lower_lo", "lower_hi"), ("nominal_lo", "nominal_hi"),
                     ("higher_lo", "higher_hi"), ("lower_hi", "nominal_lo"), ("nominal_hi", "higher_lo")):
            if not getattr(self, a) <= getattr(self, b):
                raise UserError(f"'alqg.{a}' = {getattr(self, a)} must not be above 'alqg.{b}' = {getattr(self, b)}")


@dataclass(frozen=True)
class MpcParams:
    """Constrained linear MPC solved with osqp [report: Model Predictive Control].

    Cost: the lqr weights Q, R on every prediction step plus a weight on jerk; hard
    limits on a_des (params.limits) and on its rate; a soft minimum gap.
    """

    step_s: float = param(0.1, 0.02, 0.5, "s", "prediction step: coarser than the tick so the horizon stays small")
    horizon_steps: int = param(30, 5, 100, "-", "horizon N: 3 s at 0.1 s, about two time gaps ahead")
    r_jerk: float = param(0.3, 0.0, 1e4, "s^6/m^2",
                          "weight on the rate of change of a_des: smooths the noise (jerk p95 0.7 against lqr's 1.1 "
                          "m/s^3 on lead-sinusoidal-noisy) for a larger distance error")
    jerk_max_mps3: float = param(2.5, 0.2, 20.0, "m/s^3", "hard limit on |d a_des/dt| (ISO 15622 cites 2.5 m/s^3)")
    min_gap_fraction: float = param(0.5, 0.05, 0.95, "-",
                                    "planned gap >= this * d_des: 0.75 s at tau_h 1.5 s (ISO 15622's minimum "
                                    "steady time gap is 0.8 s), 0.5 d0 at standstill")
    gap_slack_weight_per_m: float = param(100.0, 0.0, 1e4, "1/m",
                                          "linear cost per step on the minimum-gap violation (soft so the QP stays "
                                          "feasible); met exactly when it can be only while above the constraint's "
                                          "multiplier, which grows with the lqr weights (about 1000 for 100x r); "
                                          "much larger slows osqp's convergence")
    gap_slack_weight_per_m2: float = param(10.0, 0.0, 1e4, "1/m^2", "quadratic cost per step on the violation")
    max_iter: int = param(400, 10, 10000, "-", "osqp iterations before falling back to the LQR output")


@dataclass(frozen=True)
class QlearnParams:
    """Data-based Q-function controller [report eqs. 35-65]; the cost r(x, u) uses the lqr weights."""

    sample_period_s: float = param(0.1, 0.01, 1.0, "s",
                                   "control and learning period, u held in between (TD samples need one input"
                                   " per transition); 0.1 s is a multiple of the 50 ms radar cycle and the ticks")
    window_samples: int = param(150, 11, 5000, "-",
                                "sliding window N of the least-squares fit (eqs. 48-51): 15 s at 0.1 s, several"
                                " closed-loop time constants, so the state covers more than one direction")
    update_every_samples: int = param(10, 1, 10000, "-", "samples between policy updates (1 s at 0.1 s)")
    ridge_lambda: float = param(1e-6, 0.0, 1.0, "-",
                                "ridge lambda of eq. 63, relative to a standardised feature's variance (eq. 65):"
                                " keeps the solve regular; 1e-4 already biases K in SIL windows (condition ~1e5)")
    instrumental: bool = param(True, doc="fit with phi(x, u) as instruments (LSTD), unbiased by noise in x_next;"
                                         " false: the report's normal equations (eq. 63), biased by it")
    steady_lead: bool = param(True, doc="correct each transition to a lead at constant speed, so that the"
                                        " lead's acceleration, no part of the Q-function, does not bias the fit")
    max_condition: float = param(1e7, 10.0, 1e16, "-",
                                 "refuse an update whose feature correlation matrix is worse conditioned (too"
                                 " little excitation); well-excited windows measure 1e2 to 2e5")
    max_gain_change: float = param(1.0, 0.01, 10.0, "-",
                                   "refuse an update changing K by more than this, relative: |K_new - K| / |K|")
    slowest_time_constant_s: float = param(60.0, 1.0, 1e4, "s",
                                           "refuse a policy whose closed loop on the ZOH design model is slower"
                                           " than this (or unstable); the LQR's slowest is about 2 s")
    probe_amplitude_mps2: float = param(0.2, 0.0, 1.0, "m/s^2",
                                        "peak of the probing sum of sines added to u: excitation the policy"
                                        " iteration needs (0: u = -K x, the fit is singular and K stays)")
    initial_gain_scale: float = param(1.0, 0.1, 2.0, "-",
                                      "learning starts from this multiple of the LQR gain at sample_period_s")


@dataclass(frozen=True)
class RobustParams:
    """2-DOF pole-placement controller [report eqs. 16-19].

    No fields: the report's cost (eq. 19) weighs error and input equally, so the design is fixed
    by the plant (``plant``) and the time gap; it is discretised by Tustin (see upper/robust.py).
    """


@dataclass(frozen=True)
class CruiseParams:
    """Speed control (CCS) when no target is followed: a_des = k * (v_set - v)."""

    k_speed_per_s: float = param(0.35, 0.05, 2.0, "1/s", "speed-error gain")


@dataclass(frozen=True)
class SwitchingParams:
    """Throttle/brake and CCS/ACC switching [report: Switching logic]."""

    buffer_mps2: float = param(0.05 * G_MPS2, 0.0, 0.2 * G_MPS2, "m/s^2",
                               "[report] half-width h of the buffer zone around the coast-down line: throttle above "
                               "it by more than h, brake below it by more than h, neither inside")
    t_safety: float = param(1.12, 1.0, 2.0, "-",
                            "[report] in distance control the gap may grow to t_safety * d_desire before speed "
                            "control takes over again (L_desire)")
    lead_faster_mps: float = param(1.0, 0.0, 5.0, "m/s",
                                   "velocity criterion: a lead this much faster than ego while distance control "
                                   "still slows the car hands over to speed control")
    approach_margin_mps2: float = param(0.1, 0.0, 1.0, "m/s^2",
                                        "approach criterion (ours): distance control starts once it asks this much "
                                        "less than speed control (beyond L_desire: and than the present demand), "
                                        "before the gap is down to d_desire; also the hysteresis of the velocity "
                                        "criterion's hold on the demand")


@dataclass(frozen=True)
class ApproachParams:
    """Closing in on a slower lead from far away (ours; the report's designs are linear about the desired gap)."""

    decel_mps2: float = param(1.5, 0.3, 2.4, "m/s^2",
                              "the constant deceleration a far approach is planned with: closing speed is kept "
                              "below sqrt(2 decel room) + closing_margin; below the -0.25 g comfort limit so that "
                              "there is room for a lead that slows down meanwhile")
    closing_margin_mps: float = param(1.0, 0.0, 5.0, "m/s",
                                      "closing speed still allowed on reaching the final gap, left to the distance "
                                      "controller; keeps the approach out of steady following")
    gain_per_s: float = param(1.0, 0.1, 5.0, "1/s", "how fast a closing speed above the allowed one is braked off")
    closing_fade_mps: float = param(1.0, 0.1, 5.0, "m/s",
                                    "the bound fades in over this much closing speed above closing_margin, so that "
                                    "radar-rate noise about the margin does not switch it on and off")
    min_room_m: float = param(1.0, 0.1, 10.0, "m", "the room to d_desire is taken as at least this")
    fade_m: float = param(5.0, 0.1, 50.0, "m",
                          "the bound fades out over this last room before d_desire, where the distance "
                          "controllers act on their own")


@dataclass(frozen=True)
class ModeParams:
    """Driver override, stop & go and fault handover."""

    accel_pedal_override_pct: float = param(3.0, 0.0, 50.0, "%", "accelerator pedal above this overrides ACC")
    resume_accel_mps2: float = param(0.3, 0.0, 2.0, "m/s^2", "demand that releases the standstill hold")
    lead_drives_off_mps: float = param(0.5, 0.1, 5.0, "m/s", "lead must pull away this fast to release the hold")
    auto_resume_s: float = param(3.0, 0.0, 30.0, "s",
                                 "a stop shorter than this resumes by itself when the lead drives off; after a "
                                 "longer one the driver's resume is needed (full-speed-range ACC)")
    standstill_speed_mps: float = param(0.1, 0.0, 1.0, "m/s", "below this the car counts as stopped")
    stop_speed_mps: float = param(2.0, 0.0, 5.0, "m/s",
                                  "below this, behind a stopped lead, the car is brought to a stop at d0 rather "
                                  "than creeping up on it")
    stop_decel_mps2: float = param(0.8, 0.1, 2.0, "m/s^2",
                                   "least deceleration of that stop (beyond the coast line and buffer zone, so it "
                                   "brakes)")
    standstill_hold_bar: float = param(20.0, 0.0, 80.0, "bar", "pressure that holds the car at a stop")
    fault_brake_ramp_bar_per_s: float = param(20.0, 1.0, 200.0, "bar/s",
                                              "on a fault the brake request is ramped out at this rate (a stopped "
                                              "car keeps its hold): a controlled handover, not a release")


@dataclass(frozen=True)
class LimitParams:
    """Comfort envelope for the desired acceleration [report: u in [-0.25 g, 0.25 g]], ISO 15622 jerk."""

    a_max_mps2: float = param(0.25 * G_MPS2, 0.1, 0.5 * G_MPS2, "m/s^2", "largest desired acceleration")
    a_min_mps2: float = param(-0.25 * G_MPS2, -0.35 * G_MPS2, -0.1, "m/s^2",
                              "largest desired deceleration (ISO 15622 allows 3.5 m/s^2 averaged at speed)")
    jerk_max_mps3: float = param(2.0, 0.5, 5.0, "m/s^3",
                                 "rate limit on the desired acceleration: ISO 15622's 2.5 m/s^3 at high speed "
                                 "less what the lower loop adds catching up after the buffer zone (2.5 on the "
                                 "demand gave 2.6-3.1 m/s^3 on the car)")


@dataclass(frozen=True)
class SafetyParams:
    """Forward collision warning and automatic emergency braking, beyond the comfort envelope."""

    fcw_ttc_s: float = param(2.5, 0.5, 6.0, "s", "warn when time-to-collision falls below this")
    aeb_ttc_s: float = param(1.4, 0.3, 4.0, "s", "brake automatically when time-to-collision falls below this")
    aeb_release_ttc_s: float = param(3.0, 0.5, 10.0, "s",
                                     "emergency braking ends once the car stopped, or it no longer closes in "
                                     "and time-to-collision is above this")
    aeb_decel_mps2: float = param(8.0, 3.0, 11.0, "m/s^2", "deceleration the emergency brake asks for")
    aeb_pressure_max_bar: float = param(160.0, 20.0, 250.0, "bar", "largest pressure the emergency brake may request")
    min_speed_mps: float = param(1.0, 0.0, 10.0, "m/s", "no warning or emergency braking below this speed")
    fcw_hold_s: float = param(1.0, 0.0, 5.0, "s", "a warning stays on at least this long")

    def check(self) -> None:
        from hilbase.errors import UserError
        if not self.aeb_ttc_s < self.fcw_ttc_s <= self.aeb_release_ttc_s:
            raise UserError("'safety' thresholds must satisfy aeb_ttc_s < fcw_ttc_s <= aeb_release_ttc_s")


@dataclass(frozen=True)
class VehicleModelParams:
    """The ECU's own model of the car: feed-forward, coast-down (switching) line, brake gain.

    Deliberately the ECU's estimate, not the simulator's truth: the box on the
    bench knows only what was calibrated into it.
    """

    mass_kg: float = param(1600.0, 500.0, 5000.0, "kg", "vehicle mass estimate")
    cda_m2: float = param(0.62, 0.1, 3.0, "m^2", "drag area Cd*A estimate")
    air_density_kgpm3: float = param(1.2, 0.9, 1.4, "kg/m^3", "air density")
    rolling_coeff: float = param(0.010, 0.0, 0.05, "-", "rolling resistance estimate")
    drive_force_max_n: float = param(6000.0, 500.0, 30000.0, "N", "traction force at full throttle, low speed")
    drive_power_max_w: float = param(90e3, 10e3, 500e3, "W", "power at full throttle")
    throttle_v_closed: float = param(0.5, 0.0, 2.0, "V", "throttle voltage at 0 %")
    throttle_v_open: float = param(4.5, 3.0, 5.0, "V", "throttle voltage at 100 %")
    brake_force_per_bar_n: float = param(100.0, 10.0, 500.0, "N/bar", "brake force per bar of pressure")
    engine_brake_force_n: float = param(650.0, 0.0, 5000.0, "N",
                                        "engine drag at closed throttle estimate (part of the coast-down line)")
    engine_brake_fade_mps: float = param(3.0, 0.1, 10.0, "m/s", "engine braking fades out below this speed")
    powertrain_delay_s: float = param(0.1, 0.0, 0.5, "s",
                                      "throttle-to-force dead time estimate: the throttle PID's error is taken "
                                      "against a_des delayed by this and lagged by powertrain_lag_s")
    powertrain_lag_s: float = param(0.25, 0.0, 2.0, "s", "throttle-to-force time constant estimate")

    def engine_brake_n(self, speed_mps: float) -> float:
        """Engine drag at closed throttle at this speed."""
        fade = min(1.0, max(0.0, speed_mps) / self.engine_brake_fade_mps)
        return self.engine_brake_force_n * fade

    def coast_force_n(self, speed_mps: float) -> float:
        """What slows the car with throttle closed and no brake: drag, rolling resistance (while
        it rolls) and engine drag. Over the mass, the coast-down (switching) line."""
        rolling = self.rolling_coeff * self.mass_kg * G_MPS2 if speed_mps > ROLLING_MIN_SPEED_MPS else 0.0
        return 0.5 * self.air_density_kgpm3 * self.cda_m2 * speed_mps * speed_mps + rolling \
            + self.engine_brake_n(speed_mps)

    def pedal_span_n(self, speed_mps: float) -> float:
        """Force the pedal's travel spans: full throttle's, plus the engine drag opening it takes away."""
        return min(self.drive_force_max_n, self.drive_power_max_w / max(speed_mps, 1.0)) \
            + self.engine_brake_n(speed_mps)

    def throttle_v(self, pct: float) -> float:
        """Throttle percent as the pedal sensor's voltage, linear from closed to open."""
        return self.throttle_v_closed + 0.01 * pct * (self.throttle_v_open - self.throttle_v_closed)


@dataclass(frozen=True)
class ThrottleParams:
    """Fuzzy gain-scheduled PID on the acceleration error, output throttle % [report: Throttle Controller].

    k_p and k_i move inside Ziegler-Nichols ranges from the ultimate gain K_u and period T_u of the
    throttle loop under P control (eqs. 67-68); ``acc-hil identify`` measures K_u and T_u on the
    simulated plant and prints this table.

    The defaults are ours: the report gives none for K_u, T_u, and its factors (0.3, 0.7, 1, 0.25)
    are for a PID that works alone. Ours only trims the vehicle model's feed-forward, on a measured
    acceleration with 0.05 m/s^2 of noise, so it runs softer: k_p 15-35 %/(m/s^2) (gain margin 2.5
    or more), k_i 40-160 %/(m/s^2)/s. The report's factors (k_p 26-62, k_i 170-680) leave the loop
    near its stability limit on vehicle_sim: a +1 m/s^2 step overshoots 17 % and still swings
    0.17 m/s^2 after 1.5 s. Ours: 90 % in 0.67 s (0.1 s of it the car's dead time), 2 % over,
    0.3 % rms throttle jitter from the sensor noise, a 3 % grade trimmed out in 0.45 s.
    """

    lpf_wn_rad_s: float = param(10.0, 1.0, 50.0, "rad/s", "[report] natural frequency of the 2nd-order low-pass on a_des")
    lpf_zeta: float = param(1.0, 0.3, 2.0, "-", "[report] damping of that low-pass")
    k_fe: float = param(2.0, 0.01, 100.0, "s^2/m",
                        "input scaling of e onto the fuzzy universe [-1, 1]: |e| >= 0.5 m/s^2 is big (a transient)")
    k_fec: float = param(0.2, 0.001, 100.0, "s^3/m",
                         "input scaling of de/dt onto [-1, 1]: 5 m/s^3 is big; the filtered sensor noise is ~1 m/s^3")
    k_fp: float = param(1.0, 0.0, 2.0, "-", "output scaling of u_fp (clipped to [0, 1])")
    k_fi: float = param(1.0, 0.0, 2.0, "-", "output scaling of u_fi (clipped to [0, 1])")
    ku_pct_per_mps2: float = param(90.6, 0.1, 1000.0, "%/(m/s^2)",
                                   "ultimate gain K_u; default: `acc-hil identify` on the default car at 50 km/h, "
                                   "10 ms tick, sensor noise on")
    tu_s: float = param(0.497, 0.01, 10.0, "s", "ultimate period T_u; default: the same identification")
    zn_kp_min: float = param(0.17, 0.0, 1.0, "-", "k_p,min = zn_kp_min * K_u (report: 0.3)")
    zn_kp_max: float = param(0.4, 0.0, 1.0, "-", "k_p,max = zn_kp_max * K_u (report: 0.7)")
    zn_ti_max_tu: float = param(4.2, 0.05, 10.0, "-", "k_i,min = K_u / (zn_ti_max_tu * T_u) (report: 1)")
    zn_ti_min_tu: float = param(1.05, 0.01, 10.0, "-", "k_i,max = K_u / (zn_ti_min_tu * T_u) (report: 0.25)")
    kd_pct_s_per_mps2: float = param(0.0, 0.0, 100.0, "%/(m/s^3)",
                                     "fixed derivative gain k_d; 0: de/dt of the noisy measurement only schedules")
    feedforward: float = param(1.0, 0.0, 1.5, "-",
                               "share of the vehicle model's throttle for a_des added to the PID (0: PID alone, "
                               "as the report; 1: the PID only corrects the model's error)")
    rate_pct_per_s: float = param(200.0, 1.0, 2000.0, "%/s",
                                  "throttle rate limit: 8 m/s^3 of drive force at low speed, above what the "
                                  "jerk-limited demand needs at any speed (133 %/s at 30 m/s)")
    accel_filter_s: float = param(0.05, 0.0, 1.0, "s", "time constant of the low-pass on the measured acceleration")

    def zn_ranges(self, ku: float, tu: float) -> tuple[tuple[float, float], tuple[float, float]]:
        """([k_p,min, k_p,max], [k_i,min, k_i,max]) from K_u and T_u with these factors."""
        return ((self.zn_kp_min * ku, self.zn_kp_max * ku),
                (ku / (self.zn_ti_max_tu * tu), ku / (self.zn_ti_min_tu * tu)))

    def check(self) -> None:
        from hilbase.errors import UserError
        if self.zn_kp_min > self.zn_kp_max or self.zn_ti_max_tu < self.zn_ti_min_tu:
            raise UserError("'throttle' Ziegler-Nichols factors must give k_p,min <= k_p,max and k_i,min <= k_i,max")


@dataclass(frozen=True)
class BrakeParams:
    """Incremental PID on brake pressure, eqs. 74-75 [report: Brake Controller]; the report gives no gains.

    Ours, tuned in closed loop on vehicle_sim with the feed-forward (16 bar per m/s^2 on the
    default model): a -2 m/s^2 step reaches 90 % in 0.70 s under the 40 bar/s rate limit (0.37 s
    with 150 bar/s), 6 % over (the model's 7 % mass error), 0.2 bar rms of pressure noise; a 3 %
    grade is trimmed out in 0.55 s. ACC's demand, jerk-limited to 2 m/s^3, never steps.
    """

    kp_bar_per_mps2: float = param(15.0, 0.0, 200.0, "bar/(m/s^2)", "K_p")
    ti_s: float = param(0.3, 0.01, 100.0, "s", "integral time T_i")
    td_s: float = param(0.0, 0.0, 10.0, "s", "derivative time T_d")
    feedforward: float = param(1.0, 0.0, 1.5, "-", "share of the vehicle model's pressure for a_des added")
    rate_bar_per_s: float = param(40.0, 1.0, 2000.0, "bar/s",
                                  "pressure rate limit in comfort braking: about 2.5 m/s^3 on the default car, so "
                                  "that the brake, coming in after the buffer zone h behind the demand, does not "
                                  "jerk the car (150 bar/s: a 0.5 m/s^2 step in 0.1 s); the AEB is not limited")
    pressure_max_bar: float = param(80.0, 10.0, 200.0, "bar", "largest pressure comfort ACC may request")


@dataclass(frozen=True)
class PerceptionParams:
    """In-lane target selection from radar and camera objects."""

    lane_half_width_m: float = param(1.8, 0.5, 3.0, "m", "radar object counts as in-lane within this offset")
    max_range_m: float = param(150.0, 10.0, 250.0, "m", "ignore objects farther away")
    camera_min_confidence_pct: float = param(50.0, 0.0, 100.0, "%", "camera object usable above this")
    match_distance_m: float = param(4.0, 0.5, 20.0, "m", "radar and camera objects match within this")
    camera_lane_margin_m: float = param(1.0, 0.0, 2.0, "m",
                                        "a radar object this far outside the lane is in-lane if the camera says so")


@dataclass(frozen=True)
class EcuParams:
    """The whole ECU calibration."""

    controller: str = "lqr"
    source: str = param("", doc="what made this parameter set, e.g. the calibration session that wrote it; "
                                "informational, the ECU ignores it")
    spacing: SpacingParams = field(default_factory=SpacingParams)
    plant: PlantParams = field(default_factory=PlantParams)
    lqr: LqrParams = field(default_factory=LqrParams)
    pid: PidParams = field(default_factory=PidParams)
    lqg: LqgParams = field(default_factory=LqgParams)
    alqg: AlqgParams = field(default_factory=AlqgParams)
    mpc: MpcParams = field(default_factory=MpcParams)
    qlearn: QlearnParams = field(default_factory=QlearnParams)
    robust: RobustParams = field(default_factory=RobustParams)
    cruise: CruiseParams = field(default_factory=CruiseParams)
    switching: SwitchingParams = field(default_factory=SwitchingParams)
    approach: ApproachParams = field(default_factory=ApproachParams)
    modes: ModeParams = field(default_factory=ModeParams)
    limits: LimitParams = field(default_factory=LimitParams)
    safety: SafetyParams = field(default_factory=SafetyParams)
    vehicle_model: VehicleModelParams = field(default_factory=VehicleModelParams)
    throttle: ThrottleParams = field(default_factory=ThrottleParams)
    brake: BrakeParams = field(default_factory=BrakeParams)
    perception: PerceptionParams = field(default_factory=PerceptionParams)
    supervision: SupervisionParams = field(default_factory=SupervisionParams)
    plausibility: PlausibilityParams = field(default_factory=PlausibilityParams)

    def check(self) -> None:
        from acc_ecu.upper import REGISTRY
        from hilbase.errors import UserError

        if self.controller not in REGISTRY:
            raise UserError(f"'controller' = '{self.controller}' is unknown; known: {', '.join(REGISTRY)}")


def load_params(path: str | None = None, controller: str | None = None) -> EcuParams:
    """The calibration file over the defaults, with a controller choice on top."""
    p = hparams.load(EcuParams, path)
    if controller is not None:
        p = dataclasses.replace(p, controller=controller)
        p.check()
    return p
