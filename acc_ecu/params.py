"""Every calibratable ECU parameter, declared once: default, range, unit, doc.

Values the report gives are marked [report]; the rest are our choices, plausible
for a mid-size passenger car, and all can be overridden from a TOML file whose
tables mirror these dataclasses (``acc-hil params`` prints them all as such a file).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from hilbase import params as hparams
from hilbase.params import param

G_MPS2 = 9.80665


@dataclass(frozen=True)
class SpacingParams:
    """Constant time-gap spacing d_des = tau_h * v + d0 [report eq. 8]."""

    d0_m: float = param(5.0, 1.0, 20.0, "m", "standstill distance d0")
    default_time_gap_s: float = param(1.5, 0.8, 3.0, "s", "tau_h until the driver's setting arrives")
    time_gap_min_s: float = param(0.8, 0.5, 3.0, "s", "shortest time gap accepted (ISO 15622: 0.8 s)")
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
    nominal one (lower_hi < nominal_lo, higher_lo > nominal_hi): a rule's ratio then stays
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

    def check(self) -> None:
        """Each level's box must be proper, and 'lower'/'higher' clear of 'nominal', as said above."""
        from hilbase.errors import UserError
        for a, b in (("lowest_lo", "lowest_hi"), ("lower_lo", "lower_hi"), ("nominal_lo", "nominal_hi"),
                     ("higher_lo", "higher_hi"), ("lower_hi", "nominal_lo"), ("nominal_hi", "higher_lo")):
            if not getattr(self, a) < getattr(self, b):
                raise UserError(f"'alqg.{a}' = {getattr(self, a)} must be below 'alqg.{b}' = {getattr(self, b)}")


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
    """Speed control when no target is followed: a_des = k * (v_set - v)."""

    k_speed_per_s: float = param(0.35, 0.05, 2.0, "1/s", "speed-error gain")
    mode_hysteresis_mps2: float = param(0.05, 0.0, 1.0, "m/s^2",
                                        "margin before cruise/follow arbitration changes its choice")


@dataclass(frozen=True)
class ModeParams:
    """Driver override and stop & go thresholds."""

    accel_pedal_override_pct: float = param(3.0, 0.0, 50.0, "%", "accelerator pedal above this overrides ACC")
    resume_accel_mps2: float = param(0.3, 0.0, 2.0, "m/s^2", "demand that releases the standstill hold")
    lead_drives_off_mps: float = param(0.5, 0.1, 5.0, "m/s", "lead must pull away this fast to release the hold")


@dataclass(frozen=True)
class LimitParams:
    """Comfort envelope for the desired acceleration [report: u in [-0.25 g, 0.25 g]]."""

    a_max_mps2: float = param(0.25 * G_MPS2, 0.1, 0.5 * G_MPS2, "m/s^2", "largest desired acceleration")
    a_min_mps2: float = param(-0.25 * G_MPS2, -0.5 * G_MPS2, -0.1, "m/s^2", "largest desired deceleration")


@dataclass(frozen=True)
class LowerParams:
    """The ECU's own model of the car, for the simple acceleration-to-actuator map.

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
    brake_pressure_max_bar: float = param(80.0, 10.0, 200.0, "bar", "largest pressure the ACC may request")
    ki_accel_per_s: float = param(0.8, 0.0, 10.0, "1/s", "integral gain on acceleration error")
    correction_max_mps2: float = param(1.0, 0.0, 3.0, "m/s^2", "bound on the integral correction")
    standstill_hold_bar: float = param(20.0, 0.0, 80.0, "bar", "pressure that holds the car at a stop")
    standstill_speed_mps: float = param(0.1, 0.0, 1.0, "m/s", "below this the car counts as stopped")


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
class TimeoutParams:
    """Input supervision: an input older than this many cycle times is stale."""

    stale_cycles: float = param(3.0, 1.0, 20.0, "-", "age limit, in the frame's own cycle times")


@dataclass(frozen=True)
class EcuParams:
    """The whole ECU calibration."""

    controller: str = "lqr"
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
    modes: ModeParams = field(default_factory=ModeParams)
    limits: LimitParams = field(default_factory=LimitParams)
    lower: LowerParams = field(default_factory=LowerParams)
    perception: PerceptionParams = field(default_factory=PerceptionParams)
    timeouts: TimeoutParams = field(default_factory=TimeoutParams)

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
