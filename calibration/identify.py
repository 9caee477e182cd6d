"""`acc-hil identify`: the throttle loop's ultimate gain K_u and period T_u, by relay feedback.

The ECU's throttle controller [report: Throttle Controller] moves k_p and k_i inside
Ziegler-Nichols ranges of K_u and T_u, the gain and the period of oscillation at the stability
limit under P control (the report's k_p in [0.3, 0.7] K_u, k_i in [K_u / T_u, K_u / (0.25 T_u)];
the factors are the calibration's ``throttle.zn_*``). Raising a P gain on a car until it
oscillates means driving the loop unstable, with an amplitude nothing bounds. An
Astrom-Hagglund relay experiment finds the same point without that: throttle = u0 + d or
u0 - d by the sign of the error makes the loop oscillate by itself where its phase lag is 180
degrees, at an amplitude a that d sets and bounds. The relay's describing function 4d / (pi a)
is then the gain that just sustains that oscillation: K_u = 4d / (pi a), T_u its period.

The experiment runs in SIL (``calibration.sil.lockstep``, the ECU's own loop) through the DBC
codec: VEHICLE_STATE in every 10 ms, ACC_THROTTLE out every tick, the command acting from the
next simulator step, so the CAN sampling, the ECU tick and the signals' resolution belong to
the identified loop as they do to the loop the throttle controller closes. Its feedback is the
controller's too: LongAccel low-passed with ``throttle.accel_filter_s``, first order,
``y += dt / (tau + dt) * (x - y)`` once per tick (acc_ecu.lower.filters.LowPass1); throttle
percent goes to volts through the calibration's ``vehicle_model`` map. Not in the loop: the
throttle rate limit (a nonlinearity that would make K_u depend on the amplitude), feed-forward
and the a_des low-pass (both outside the feedback path).

Two phases. Settle: integral control of the filtered acceleration to zero, from the calibration
model's throttle for the speed; its last second gives u0, the throttle holding the speed, and its
last two seconds the rms of the filtered acceleration about its trend, the noise the relay has to
beat. Relay: u0 +/- d, no hysteresis (hysteresis e would move the oscillation off the -180 degree
point by asin(e / a), tens of degrees at the amplitudes a car allows); d defaults to 90 % of the
room u0 leaves to closed (or full) throttle, at most 10 %: as large as fits, since a = 4d / (pi K_u)
is what has to beat the noise. With engine braking u0 is (resistance + F_eng) / (F_max + F_eng),
12 % or more on the default car at every speed in range, so there the 10 % cap applies; the
share is for cars with little engine drag. The cap is not lower because K_u grows with speed as
the power limit cuts F_max: on the default car with sensor noise a 5 % relay already moves K_u by
6 % at 100 km/h and sinks into the noise above about 140 km/h, where 10 % still swings four noise
rms.

The first ``TRANSIENT_S`` of the relay are discarded. Cycles run between upward crossings of the
acceleration's mean, counted only once it has left a band of two noise rms (noise around a
crossing is not a cycle); T_u is their mean period (the relay switches on ticks, so without noise
a whole number of ticks each half cycle). In each cycle, the first Fourier harmonic of
the acceleration (a) and of the relay output (4d / pi for a clean relay) at the cycle's own
period; K_u is the mean of the second over the mean of the first, i.e. 4d / (pi a) with both
taken from the records. Half the peak-to-peak, the textbook a, is not the sine's amplitude the
formula assumes and is inflated by the noise (on the default car K_u 7 % low without noise, 10-14 %
with the default sensor noise at 50-100 km/h); the harmonic is neither.

No sustained oscillation is a UserError, not a number: too few cycles, periods too irregular, an
amplitude not clearly above the noise (the relay then switches on the noise, not on the loop),
or within a few steps of LongAccel's resolution (the limit cycle is the quantiser's). A car
with no powertrain dead time (vehicle ``powertrain_delay_s = 0``) gets there: its loop reaches
-180 degrees only through the sampling and the filter, at six ticks' period, where the powertrain
lag leaves a swing of a few mm/s^2, a few LongAccel steps and a fraction of the noise. The default
car's 0.1 s dead time puts the point near 0.5 s, where the relay swings 0.05-0.15 m/s^2.

``--write``: a new file gets the table; an existing one only with ``force``, and then only
``throttle.ku_pct_per_mps2`` and ``tu_s`` change (replaced in, or added to, its ``[throttle]``
table), comments and everything else kept. Either way the result must load with
acc_ecu.params before it replaces anything.
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np

from acc_ecu.lower.filters import LowPass1
from acc_ecu.params import EcuParams, ThrottleParams, VehicleModelParams, load_params
from calibration.sil import lockstep
from acc_ecu.tick import DEFAULT_TICK_S, check_tick
from dbc import Network
from hilbase.errors import UserError
from hilbase.params import from_mapping
from vehicle_sim import scenario as scenarios
from vehicle_sim.node import SimNode
from vehicle_sim.vehicle import VehicleParams

SPEED_RANGE_KPH = (10.0, 180.0)
RELAY_MAX_PCT = 50.0
DURATION_RANGE_S = (10.0, 600.0)
DEFAULT_SPEED_KPH = 50.0
DEFAULT_DURATION_S = 30.0
SEED = 1  # sensor noise seed: the same experiment gives the same numbers

SETTLE_S = 5.0  # integral settle phase; u0 from its last second, the noise from its last two
TRANSIENT_S = 2.0  # relay cycles discarded while the oscillation builds up
# %/(m/s^2)/s: crossover 2.2 rad/s on the default car ((F_max + F_eng) / m = 0.045 m/s^2 per %), phase margin
# about 40 degrees with its lag, dead time and filter; without noise it ends within a couple of LongAccel steps.
SETTLE_KI = 50.0
AUTO_RELAY_SHARE, AUTO_RELAY_MAX_PCT = 0.9, 10.0
MIN_CYCLES = 6
MAX_PERIOD_CV = 0.25  # std / mean of the cycle periods: more is switching on noise, not a limit cycle
NOISE_MARGIN = 3.0  # a must exceed this many times the settle phase's noise rms
CROSSING_BAND = 2.0  # a cycle counts once the acceleration left +/- this many noise rms
RESOLUTION_STEPS = 5.0  # a must exceed this many LongAccel steps: a step is then at most a tenth of the swing

KU_KEY, TU_KEY = "ku_pct_per_mps2", "tu_s"


@dataclass(frozen=True)
class Relay:
    """The relay: u0 + d while the error is positive, u0 - d while negative, unchanged at exactly 0."""

    u0_pct: float
    d_pct: float

    def step(self, error: float, high: bool) -> tuple[float, bool]:
        if error > 0.0:
            high = True
        elif error < 0.0:
            high = False
        return (self.u0_pct + self.d_pct if high else self.u0_pct - self.d_pct), high


def model_throttle_pct(model: VehicleModelParams, speed_mps: float) -> float:
    """The calibration model's throttle for steady speed on a flat road: the settle phase's start.

    The pedal blends the engine's drag out as it opens (frac F_max - (1 - frac) F_eng), so holding
    the speed takes frac = (resistance + F_eng) / (F_max + F_eng), as in the ECU's feed-forward.
    """
    return min(100.0, 100.0 * model.coast_force_n(speed_mps) / model.pedal_span_n(speed_mps))


def relay_for(u0_pct: float, relay_pct: float | None, speed_kph: float) -> Relay:
    """The relay around u0: amplitude ``relay_pct``, or the automatic one; refused if it would clip."""
    room = min(u0_pct, 100.0 - u0_pct)
    if room < 0.1:
        raise UserError(f"the throttle that holds {speed_kph:g} km/h is {u0_pct:.1f} %, no room for a relay; "
                        f"choose another speed")
    d = min(AUTO_RELAY_SHARE * room, AUTO_RELAY_MAX_PCT) if relay_pct is None else relay_pct
    if d > room:
        raise UserError(f"a relay of {d:.3g} % around the {u0_pct:.2f} % throttle that holds {speed_kph:g} km/h "
                        f"would clip at {'0' if u0_pct < 50.0 else '100'} %; use an amplitude below {room:.2f} % "
                        f"or another speed")
    return Relay(u0_pct, d)


class RelayNode:
    """An ECU stand-in on the bus (``receive(msg, t)``, ``tick(t, stamp)`` like EcuNode): settle, then relay."""

    def __init__(self, network: Network, params: EcuParams, speed_mps: float, relay_pct: float | None,
                 tick_s: float):
        self.network, self.tx = network, network.transmitter("ACC_ECU")
        self.speed_mps, self.relay_pct, self.tick_s = speed_mps, relay_pct, tick_s
        self.accel_lpf = LowPass1(params.throttle.accel_filter_s, tick_s)
        self.model = params.vehicle_model
        self.u_settle = model_throttle_pct(self.model, speed_mps)
        self.accel: float | None = None
        self.a_f: float | None = None
        self.relay: Relay | None = None
        self.high = False
        self.t_s: list[float] = []
        self.a_f_log: list[float] = []
        self.u_log: list[float] = []

    def receive(self, msg: can.Message, now_s: float) -> None:
        dec = self.network.decode(msg)  # an instrument, not an ECU: no supervision beyond the CRC
        if dec is None or dec.name != "VEHICLE_STATE" or not dec.ok:
            return
        self.accel = dec.signals["LongAccel"]

    def tick(self, now_s: float, stamp: float = 0.0) -> list[can.Message]:
        if self.accel is not None:
            self.a_f = self.accel_lpf.step(self.accel, self.a_f)
        if now_s < SETTLE_S - 1e-9 or self.a_f is None:
            if self.a_f is not None:
                self.u_settle = min(100.0, max(0.0, self.u_settle - SETTLE_KI * self.a_f * self.tick_s))
            u = self.u_settle
        else:
            if self.relay is None:
                t, u = np.asarray(self.t_s), np.asarray(self.u_log)
                self.relay = relay_for(float(u[t >= SETTLE_S - 1.0].mean()), self.relay_pct, self.speed_mps * 3.6)
            u, self.high = self.relay.step(0.0 - self.a_f, self.high)
        self.t_s.append(now_s)
        self.a_f_log.append(self.a_f if self.a_f is not None else 0.0)
        self.u_log.append(u)
        return [self.tx.encode("ACC_THROTTLE", {"ThrottleActive": 1,
                                                "ThrottleVoltage": self.model.throttle_v(u)}, stamp),
                self.tx.encode("ACC_BRAKE", {"BrakeActive": 0, "EmergencyBrake": 0, "BrakePressure": 0.0}, stamp)]


@dataclass(frozen=True)
class Identification:
    """What one relay experiment measured, and the conditions it ran under."""

    ku_pct_per_mps2: float
    tu_s: float
    amplitude_mps2: float  # a: first-harmonic amplitude of the filtered acceleration, mean over the cycles
    phase_deg: float  # phase of acceleration against relay output; -180 at the stability limit
    cycles: int
    period_cv: float  # std / mean of the cycle periods
    noise_rms_mps2: float  # filtered acceleration's rms about its trend in the settle phase
    u0_pct: float
    relay_pct: float
    speed_kph: float
    end_speed_kph: float
    tick_s: float
    noise: bool
    vehicle: str

    def zn_ranges(self, throttle: ThrottleParams) -> tuple[tuple[float, float], tuple[float, float]]:
        """([k_p,min, k_p,max] in %/(m/s^2), [k_i,min, k_i,max] in %/(m/s^2)/s) with the calibration's factors."""
        return throttle.zn_ranges(self.ku_pct_per_mps2, self.tu_s)


@dataclass(frozen=True)
class Oscillation:
    """The relay phase's record reduced to what K_u and T_u need."""

    ku_pct_per_mps2: float
    tu_s: float
    amplitude_mps2: float
    phase_deg: float
    cycles: int
    period_cv: float


def experiment_scenario(speed_mps: float, duration_s: float, noise: bool) -> scenarios.Scenario:
    """Straight flat road, no targets, the ego car at the operating speed, ACC not engaged."""
    return scenarios.parse({
        "name": "identify-throttle", "description": "relay feedback on the throttle loop", "duration_s": duration_s,
        "ego": {"initial_speed_mps": speed_mps, "set_speed_mps": speed_mps, "time_gap_s": 1.5, "engaged": False},
        "road": {"grade_t_s": [0.0], "grade": [0.0]}, "sensors": {"noise": noise, "seed": SEED}}, "identify")


def _cycle_starts(x: np.ndarray, band: float) -> np.ndarray:
    """Indices just after each upward zero crossing that is followed by x > band, after x < -band."""
    starts, below, last_up = [], False, -1
    for i in range(1, len(x)):
        if x[i - 1] < 0.0 <= x[i]:
            last_up = i
        if x[i] < -band:
            below = True
        elif x[i] > band and below:
            starts.append(last_up)
            below = False
    return np.asarray(starts, dtype=int)


def _refuse_small(amplitude: float, noise_rms: float, resolution_mps2: float, what: str) -> None:
    """UserError if an oscillation of this amplitude is lost in the sensor noise or the signal's resolution."""
    if amplitude < RESOLUTION_STEPS * resolution_mps2:
        raise UserError(f"no sustained oscillation: its {what} of {amplitude:.4f} m/s^2 is within "
                        f"{RESOLUTION_STEPS:g} steps of LongAccel's resolution ({resolution_mps2:g} m/s^2), the "
                        f"limit cycle is the quantiser's; a larger relay amplitude or speed")
    if amplitude < NOISE_MARGIN * noise_rms:
        raise UserError(f"no sustained oscillation: its {what} of {amplitude:.4f} m/s^2 does not stand out of the "
                        f"filtered acceleration's noise ({noise_rms:.4f} m/s^2 rms), the relay switches on noise; a "
                        f"larger relay amplitude or speed, or --no-noise for the noise-free plant")


def analyse(t_s: np.ndarray, a_f: np.ndarray, u_pct: np.ndarray, noise_rms: float,
            resolution_mps2: float) -> Oscillation:
    """K_u, T_u and the rest from the relay phase's record; UserError if it did not oscillate steadily."""
    m = t_s >= SETTLE_S + TRANSIENT_S - 1e-9
    t, x, u = t_s[m], a_f[m] - a_f[m].mean(), u_pct[m] - u_pct[m].mean()
    if len(t) < 2:
        raise UserError("no relay phase: the experiment is shorter than its settle phase and transient")
    band = max(CROSSING_BAND * noise_rms, resolution_mps2)
    up = _cycle_starts(x, band)
    cycles = max(len(up) - 1, 0)
    if cycles < MIN_CYCLES:
        _refuse_small(0.5 * float(x.max() - x.min()), noise_rms, resolution_mps2, "swing")
        raise UserError(f"no sustained oscillation: {cycles} relay cycles swinging beyond +/-{band:.4f} m/s^2 in "
                        f"{t[-1] - t[0]:.1f} s, at least {MIN_CYCLES} needed; run longer, or with a larger relay")
    prev = up - 1
    crossing = t[prev] - x[prev] * (t[up] - t[prev]) / (x[up] - x[prev])
    periods = np.diff(crossing)
    tu = float(periods.mean())
    cv = float(periods.std() / tu)
    y1, u1 = [], []
    for i, j in zip(up[:-1], up[1:]):
        rot = np.exp(-2j * math.pi * (t[i:j] - t[i]) / (t[j] - t[i]))
        y1.append(2.0 * np.mean(x[i:j] * rot))
        u1.append(2.0 * np.mean(u[i:j] * rot))
    y1, u1 = np.asarray(y1), np.asarray(u1)
    amplitude = float(np.mean(np.abs(y1)))
    phase = -(float(-np.degrees(np.angle(np.mean(y1 / u1)))) % 360.0)  # a lag, in (-360, 0]
    _refuse_small(amplitude, noise_rms, resolution_mps2, "amplitude")
    if cv > MAX_PERIOD_CV:
        raise UserError(f"no sustained oscillation: cycle periods too irregular (std/mean {cv:.2f} over {cycles} "
                        f"cycles, at most {MAX_PERIOD_CV:g})")
    ku = float(np.mean(np.abs(u1))) / amplitude
    return Oscillation(ku, tu, amplitude, phase, cycles, cv)


def _check_inputs(speed_kph: float, relay_pct: float | None, tick_s: float, duration_s: float) -> None:
    lo, hi = SPEED_RANGE_KPH
    if not lo <= speed_kph <= hi:
        raise UserError(f"speed {speed_kph:g} km/h is out of range [{lo:g}, {hi:g}]")
    if relay_pct is not None and not 0.0 < relay_pct <= RELAY_MAX_PCT:
        raise UserError(f"relay amplitude {relay_pct:g} % is out of range (0, {RELAY_MAX_PCT:g}]")
    check_tick(tick_s)
    if not DURATION_RANGE_S[0] <= duration_s <= DURATION_RANGE_S[1]:
        raise UserError(f"duration {duration_s:g} s is out of range [{DURATION_RANGE_S[0]:g}, {DURATION_RANGE_S[1]:g}] s")


def run_relay(sim: SimNode, network: Network, params: EcuParams | None = None, relay_pct: float | None = None,
              tick_s: float = DEFAULT_TICK_S) -> Identification:
    """The relay experiment on any simulator node built on :func:`experiment_scenario`."""
    params = params or EcuParams()
    speed_mps = sim.scenario.ego.initial_speed_mps
    node = RelayNode(network, params, speed_mps, relay_pct, tick_s)
    lockstep(node, sim, tick_s, 0.0)  # the ECU's own SIL loop; its frames and timings are not needed here
    if not sim.finished:  # lockstep stops at Ctrl-C and returns; a cut-short record identifies nothing
        raise KeyboardInterrupt
    t, a_f, u = np.asarray(node.t_s), np.asarray(node.a_f_log), np.asarray(node.u_log)
    settle = (t >= SETTLE_S - 2.0) & (t < SETTLE_S - 1e-9)
    trend = np.polyval(np.polyfit(t[settle], a_f[settle], 1), t[settle])
    noise_rms = float(np.sqrt(np.mean((a_f[settle] - trend) ** 2)))
    resolution = network.message("VEHICLE_STATE").get_signal_by_name("LongAccel").scale
    osc = analyse(t, a_f, u, noise_rms, resolution)
    return Identification(osc.ku_pct_per_mps2, osc.tu_s, osc.amplitude_mps2, osc.phase_deg, osc.cycles,
                          osc.period_cv, noise_rms, node.relay.u0_pct, node.relay.d_pct, speed_mps * 3.6,
                          sim.state.v_mps * 3.6, tick_s, sim.scenario.noise, sim.vehicle.p.name)


def identify(vehicle: VehicleParams, params: EcuParams | None = None, speed_kph: float = DEFAULT_SPEED_KPH,
             relay_pct: float | None = None, tick_s: float = DEFAULT_TICK_S, duration_s: float = DEFAULT_DURATION_S,
             noise: bool = True, network: Network | None = None) -> Identification:
    """Run the relay experiment on ``vehicle`` in SIL and measure K_u and T_u (``relay_pct`` None: automatic)."""
    _check_inputs(speed_kph, relay_pct, tick_s, duration_s)
    network = network or Network.load()
    sim = SimNode(network, experiment_scenario(speed_kph / 3.6, duration_s, noise), vehicle)
    return run_relay(sim, network, params, relay_pct, tick_s)


def _sig(x: float, digits: int = 4) -> float:
    return float(f"{x:.{digits}g}")


def throttle_values(ident: Identification) -> dict[str, float]:
    """The two calibration values, rounded to what the measurement supports."""
    return {KU_KEY: _sig(ident.ku_pct_per_mps2), TU_KEY: _sig(ident.tu_s, 3)}


def range_problem(ident: Identification) -> str | None:
    """Why acc_ecu.params would refuse these values (a range), or None."""
    try:
        from_mapping(ThrottleParams, throttle_values(ident), "throttle.")
    except UserError as e:
        return str(e)
    return None


def toml_table(ident: Identification) -> str:
    """A ``[throttle]`` table with K_u and T_u, a comment saying where they come from."""
    v = throttle_values(ident)
    return (f"# acc-hil identify: {ident.vehicle} at {ident.speed_kph:g} km/h, tick {ident.tick_s * 1e3:g} ms, sensor noise "
            f"{'on' if ident.noise else 'off'}, relay {ident.relay_pct:.3g} %\n"
            f"[throttle]\n{KU_KEY} = {v[KU_KEY]!r}\n{TU_KEY} = {v[TU_KEY]!r}\n")


def report(ident: Identification, throttle: ThrottleParams) -> str:
    """The human summary: conditions, K_u, T_u, the Ziegler-Nichols ranges, then the TOML table."""
    (kp_lo, kp_hi), (ki_lo, ki_hi) = ident.zn_ranges(throttle)
    problem = range_problem(ident)
    lines = [
        f"throttle loop of {ident.vehicle} at {ident.speed_kph:g} km/h, tick {ident.tick_s * 1e3:g} ms, sensor noise "
        f"{'on (seed ' + str(SEED) + ')' if ident.noise else 'off'}",
        f"  relay +/-{ident.relay_pct:.3g} % around {ident.u0_pct:.2f} % throttle: {ident.cycles} cycles, period "
        f"std/mean {ident.period_cv:.2f}, phase {ident.phase_deg:.0f} deg",
        f"  amplitude {ident.amplitude_mps2:.4f} m/s^2 (first harmonic), noise {ident.noise_rms_mps2:.4f} m/s^2 rms, "
        f"speed at the end {ident.end_speed_kph:.1f} km/h",
        f"  K_u = {ident.ku_pct_per_mps2:.4g} %/(m/s^2)    T_u = {ident.tu_s:.3g} s",
        f"  k_p in [{throttle.zn_kp_min:g} K_u, {throttle.zn_kp_max:g} K_u] = [{kp_lo:.4g}, {kp_hi:.4g}] %/(m/s^2)",
        f"  k_i in [K_u/({throttle.zn_ti_max_tu:g} T_u), K_u/({throttle.zn_ti_min_tu:g} T_u)] = "
        f"[{ki_lo:.4g}, {ki_hi:.4g}] %/(m/s^2)/s",
        "",
        toml_table(ident).rstrip("\n"),
    ]
    if problem:
        lines.append(f"# note: acc_ecu.params refuses this table: {problem}")
    return "\n".join(lines) + "\n"


_HEADER = re.compile(r"^\s*\[\s*throttle\s*\]\s*(#.*)?$")
_ANY_HEADER = re.compile(r"^\s*\[")


def merge_throttle(text: str, values: dict[str, float]) -> str:
    """``text`` with ``[throttle]`` keys set to ``values``: existing lines replaced, missing ones added.

    Everything else - other tables, keys, comments - is kept as written. A file that keeps its
    throttle table another way (dotted keys, an inline table) is refused rather than guessed at.
    """
    before = tomllib.loads(text)
    lines = text.splitlines()
    start = next((i for i, l in enumerate(lines) if _HEADER.match(l)), None)
    if start is None:
        body = "\n".join(lines).rstrip("\n")
        out = (body + "\n\n" if body else "") + "[throttle]\n" + "".join(f"{k} = {v!r}\n" for k, v in values.items())
    else:
        end = next((i for i in range(start + 1, len(lines)) if _ANY_HEADER.match(lines[i])), len(lines))
        todo = dict(values)
        for i in range(start + 1, end):
            for k in list(todo):
                if re.match(rf"^\s*{k}\s*=", lines[i]):
                    lines[i] = f"{k} = {todo.pop(k)!r}"
        last = max((i for i in range(start, end) if lines[i].strip()), default=start)
        lines[last + 1:last + 1] = [f"{k} = {v!r}" for k, v in todo.items()]
        out = "\n".join(lines) + "\n"
    want = dict(before)
    want["throttle"] = {**before.get("throttle", {}), **values}
    try:
        merged = tomllib.loads(out)
    except tomllib.TOMLDecodeError:
        merged = None
    if merged != want:
        raise UserError("its throttle values are not in a plain [throttle] table; paste the table by hand")
    return out


def check_write_target(path: Path, force: bool) -> None:
    """Refuse, before the experiment, a target that would fail after it."""
    if path.is_dir():
        raise UserError(f"{path}: is a directory, expected a TOML file")
    if path.exists() and not force:
        raise UserError(f"{path} exists; add --force to set throttle.{KU_KEY} and {TU_KEY} in it (the rest is kept)")
    if not path.parent.is_dir():
        raise UserError(f"{path.parent}: no such directory")


def write_table(path: Path, ident: Identification, force: bool = False) -> None:
    """Write the table to a new file, or with ``force`` set the two keys in an existing calibration file.

    The result is loaded with acc_ecu.params before it replaces anything, so a file that would not
    load is never left behind.
    """
    check_write_target(path, force)
    values = throttle_values(ident)
    if path.exists():
        text = path.read_text()
        try:
            text = merge_throttle(text, values)
        except tomllib.TOMLDecodeError as e:
            raise UserError(f"{path}: malformed TOML: {e}") from None
        except UserError as e:
            raise UserError(f"{path}: {e}") from None
    else:
        text = toml_table(ident)
    tmp = path.with_name(f".{path.name}.identify-tmp")
    tmp.write_text(text)
    try:
        load_params(str(tmp))
    except UserError as e:
        tmp.unlink()
        raise UserError(f"{path}: not written, acc_ecu.params would refuse it: "
                        f"{str(e).removeprefix(str(tmp) + ': ')}") from None
    os.replace(tmp, path)
