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


@dataclass(frozen=True)
class PidParams:
    """PID on distance error and relative speed [report: PID Controller]."""

    # (pid: fields go here)


@dataclass(frozen=True)
class LqgParams:
    """LQR on Kalman-filtered states [report: Kalman Filter, eqs. 25-30]."""

    # (lqg: fields go here)


@dataclass(frozen=True)
class AlqgParams:
    """Time-varying LQG: phase-plane regions, weight boxes, coordinate descent [eqs. 31-34]."""

    # (alqg: fields go here)


@dataclass(frozen=True)
class MpcParams:
    """Constrained linear MPC solved with osqp [report: Model Predictive Control]."""

    # (mpc: fields go here)


@dataclass(frozen=True)
class QlearnParams:
    """Data-based Q-function controller [report eqs. 35-65]."""

    # (qlearn: fields go here)


@dataclass(frozen=True)
class RobustParams:
    """2-DOF pole-placement controller [report eqs. 16-19]."""

    # (robust: fields go here)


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
