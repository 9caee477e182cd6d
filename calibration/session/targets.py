"""The five calibration targets: what each tunes, on what, by which optimiser, against which objective.

================  ===========================================  =================  ==========================
target            knobs                                        optimiser          objective (lower is better)
================  ===========================================  =================  ==========================
fuzzy-pid         throttle.k_fe, k_fec, k_fp, k_fi (+ the      particle swarm     w_tr rise + w_os overshoot
                  Ziegler-Nichols factors with --zn)                              + w_iae IAE, mean of steps
buffer-zone       switching.buffer_mps2                        sweep, trade-off   throttle/brake alternations
                                                                                  vs accel tracking rms
t-safety          switching.t_safety                           sweep, trade-off   CCS/ACC switches vs gap
                                                                                  overshoot
lqr               lqr.q_d_err, q_v_rel, q_a_f, r               coordinate descent J = w_d ms(d_err)
                                                                                  + w_v ms(v_rel) + w_a ms(a)
alqg              phase 1: lqr's knobs with ALQG reduced to    coordinate descent the same J
                  LQR; phase 2: alqg.estimator and each
                  phase-plane region's rule strength
================  ===========================================  =================  ==========================

ALQG contains LQR: with every region's rule strength 0 (its boxes the nominal point) and no
Kalman filter (``alqg.estimator = false``) it computes LQR's gain and output exactly. So the
alqg session's phase 1 is the lqr session's descent on that degenerate ALQG (the same points, the
same fitness), and phase 2 turns the regions' rules (``alqg.r1_strength`` ... ``r9_strength``,
``dead_zone_strength``: 1 is the rule as declared, the report's) and the filter on from there,
region by region, accepting only improvements: a calibrated ALQG never scores worse than a
calibrated LQR on its tuning set.

A collision, or a run that never follows a target where the objective needs it, costs
``PENALTY`` on top, so no such candidate beats one that drove safely.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable, Generator

from acc_ecu.params import G_MPS2, EcuParams
from calibration.session.budget import budgeted
from calibration.session.descent import DESCENT_MIN_STEP, DESCENT_STEP, descend
from calibration.session.pso import PsoSettings, pso
from calibration.session.space import Knob, declared, knob, parse_bounds
from calibration.session.steps import StepSpec
from calibration.session.sweep import pick, sweep
from hilbase.errors import UserError
from hilbase.params import param

PENALTY = 1000.0
ALQG_STRENGTHS = tuple(f"alqg.r{k}_strength" for k in range(1, 10)) + ("alqg.dead_zone_strength",)
LQR_KEYS = ("lqr.q_d_err", "lqr.q_v_rel", "lqr.q_a_f", "lqr.r")


@dataclass(frozen=True, kw_only=True)
class Settings:
    """Everything that defines a session; session.json keeps it, and ``--resume`` reads it back through the
    same schema."""

    target: str
    scenarios: tuple[str, ...] = ()
    validation: tuple[str, ...] = ()
    seed: int = param(1, 0, 2**32 - 1, "-", "optimiser seed")
    budget: int = param(1, 1, 100_000, "-", "evaluations (candidate parameter sets)")
    tick_s: float = param(0.01, 0.01, 0.02, "s", "ECU tick")
    vehicle: str = param("", doc="vehicle name or file; empty: the default car")
    bounds: tuple[str, ...] = ()  # KEY=LO:HI: search bounds replacing a knob's defaults
    # fuzzy-pid
    speeds_kph: tuple[float, ...] = param((30.0, 60.0, 90.0), 10.0, 180.0, "km/h", "step experiments' speeds")
    step_mps2: float = param(0.5, 0.1, 2.0, "m/s^2", "acceleration step")
    w_rise: float = param(1.0, 0.0, 100.0, "1/s", "fitness weight on the 10-90 % rise time")
    w_overshoot: float = param(2.0, 0.0, 100.0, "-", "fitness weight on the overshoot (a fraction of the step)")
    w_iae: float = param(1.0, 0.0, 100.0, "s/m", "fitness weight on the IAE of the acceleration")
    zn: bool = param(False, doc="also tune the Ziegler-Nichols factors")
    identify: bool = param(True, doc="measure K_u and T_u first (acc-hil identify at 50 km/h)")
    noise: bool = param(True, doc="sensor noise in the step experiments (fixed seed)")
    particles: int = param(10, 2, 200, "-", "swarm size")
    # buffer-zone, t-safety
    weight: float = param(0.5, 0.0, 1.0, "-", "pick: weight of the first cost against the second (0.5: the knee)")
    # lqr, alqg
    w_d_err: float = param(1.0, 0.0, 1e4, "1/m^2", "objective weight on the distance error's mean square")
    w_v_rel: float = param(1.0, 0.0, 1e4, "s^2/m^2", "objective weight on the relative speed's mean square")
    w_accel: float = param(1.0, 0.0, 1e4, "s^4/m^2", "objective weight on the acceleration's mean square")
    w_jerk: float = param(0.0, 0.0, 1e4, "s^6/m^2", "objective weight on the jerk's mean square (0: the report's cost)")
    box_factor: float = param(10.0, 1.0, 1000.0, "-", "each lqr weight is searched within [1/box, box] times its base")
    lqr_budget: int = param(20, 1, 100_000, "-", "alqg: evaluations of phase 1 (the lqr descent); at most budget")

    def mapping(self) -> dict:
        """As a mapping :func:`hilbase.params.from_mapping` reads back: tuples as arrays, empty ones left to
        their default (an array in a file is never empty)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items() if v != ()}


Optimiser = Generator[list[list[float]], list, object]


@dataclass(frozen=True, kw_only=True)
class Target:
    """One calibration target (see the module docstring's table)."""

    name: str
    summary: str
    default_budget: int
    default_scenarios: tuple[str, ...]
    default_validation: tuple[str, ...]
    # knobs(settings, base) -> the knobs (for alqg: both phases', phase 1 first)
    knobs: Callable[[Settings, EcuParams], list[Knob]]
    # fitness(settings, job results) -> float
    fitness: Callable[[Settings, list[dict]], float]
    # optimiser(settings, knobs, start point in unit coordinates) -> generator
    optimiser: Callable[[Settings, list[Knob], list[float]], Optimiser]
    # extra feasibility beyond the declared ranges (e.g. the sum constraint), given the candidate's params
    feasible: Callable[[Settings, EcuParams, EcuParams], bool] = lambda s, base, p: True
    # the start of the search: changes to the base before the knobs' start values are read
    prepare: Callable[[EcuParams], EcuParams] = lambda base: base
    controller: str | None = None  # the upper controller the target tunes ("before" is the base with it)
    uses_steps: bool = False
    tradeoff: tuple[str, str] | None = None  # sweeps: the two costs, as keys of :func:`costs`


def _with_bounds(s: Settings, knobs: list[Knob]) -> list[Knob]:
    """The knobs with any ``--bounds KEY=LO:HI`` applied, within the declared ranges; a choice has none."""
    given = {}
    for text in s.bounds:
        key, lo, hi = parse_bounds(text)
        given[key] = (lo, hi)
    by_key = {k.key: k for k in knobs}
    for key in given:
        if key not in by_key:
            raise UserError(f"--bounds '{key}': not a knob of '{s.target}'; its knobs are {', '.join(by_key)}")
        if by_key[key].choices:
            raise UserError(f"--bounds '{key}': a choice among {', '.join(map(str, by_key[key].choices))}, "
                            f"it has no bounds")
    return [knob(k.key, *given[k.key], log=k.log) if k.key in given else k for k in knobs]


# ---- fuzzy-pid ----------------------------------------------------------------------------------------------

FUZZY_KNOBS = (("throttle.k_fe", 0.1, 20.0, True), ("throttle.k_fec", 0.005, 5.0, True),
               ("throttle.k_fp", 0.0, 2.0, False), ("throttle.k_fi", 0.0, 2.0, False))
ZN_KNOBS = (("throttle.zn_kp_min", 0.05, 0.7, False), ("throttle.zn_kp_max", 0.1, 1.0, False),
            ("throttle.zn_ti_max_tu", 0.5, 10.0, True), ("throttle.zn_ti_min_tu", 0.1, 5.0, True))


def _fuzzy_knobs(s: Settings, base: EcuParams) -> list[Knob]:
    spec = FUZZY_KNOBS + (ZN_KNOBS if s.zn else ())
    return _with_bounds(s, [knob(k, lo, hi, log) for k, lo, hi, log in spec])


def step_fitness(s: Settings, results: list[dict]) -> float:
    """Mean over the steps of w_tr rise + w_os overshoot + w_iae IAE."""
    per = [s.w_rise * r["rise_s"] + s.w_overshoot * r["overshoot"] + s.w_iae * r["iae_mps"] for r in results]
    return sum(per) / len(per)


def _pso(s: Settings, knobs: list[Knob], start: list[float]) -> Optimiser:
    return pso(len(knobs), math.ceil(s.budget / s.particles), s.seed, PsoSettings(particles=s.particles), start)


def step_specs(s: Settings) -> tuple[StepSpec, ...]:
    return tuple(StepSpec(speed_kph=v, step_mps2=s.step_mps2, noise=s.noise) for v in s.speeds_kph)


def validation_steps(s: Settings) -> tuple[StepSpec, ...]:
    """Held-out steps: two speeds between and beyond the tuning ones, and a step twice as large."""
    return (StepSpec(speed_kph=45.0, step_mps2=s.step_mps2, noise=s.noise),
            StepSpec(speed_kph=75.0, step_mps2=s.step_mps2, noise=s.noise),
            StepSpec(speed_kph=50.0, step_mps2=2.0 * s.step_mps2, noise=s.noise))


# ---- buffer-zone, t-safety ------------------------------------------------------------------------------------

def costs(results: list[dict]) -> dict[str, float]:
    """The sweeps' costs over a scenario set (one result per scenario)."""
    n = len(results)
    track = [r["accel_tracking_rms_mps2"] for r in results if r["accel_tracking_rms_mps2"] is not None]
    return {"actuator_alternations": float(sum(r["actuator_alternations"] for r in results)),
            "accel_tracking_rms_mps2": math.sqrt(sum(x * x for x in track) / len(track)) if track else PENALTY,
            "ccs_acc_switches": float(sum(r["ccs_acc_switches"] for r in results)),
            "gap_overshoot_m": sum(r["gap_overshoot_m"] for r in results) / n,
            "collisions": float(sum(bool(r["collision"]) for r in results))}


def _tradeoff_fitness(a: str, b: str) -> Callable[[Settings, list[dict]], float]:
    """For the progress bar and convergence plot only (the pick is :func:`pick` over the whole sweep):
    weight * a + (1 - weight) * b on costs scaled by typical magnitudes, plus collisions."""
    def fitness(s: Settings, results: list[dict]) -> float:
        c = costs(results)
        return s.weight * c[a] / TYPICAL[a] + (1.0 - s.weight) * c[b] / TYPICAL[b] + PENALTY * c["collisions"]
    return fitness


# Magnitudes of the sweeps' costs over a default scenario set, so that the progress bar's and convergence
# plot's single figure weighs both about equally; the pick itself normalises over the sweep.
TYPICAL = {"actuator_alternations": 10.0, "accel_tracking_rms_mps2": 0.1, "ccs_acc_switches": 5.0, "gap_overshoot_m": 5.0}


def _sweep(s: Settings, knobs: list[Knob], start: list[float]) -> Optimiser:
    return sweep(s.budget)


def sweep_pick(s: Settings, target: Target, records: list[dict]) -> dict:
    """The record chosen on the trade-off among the sweep's collision-free points (all, if none is)."""
    a, b = target.tradeoff
    rows = [(r, costs(r["results"])) for r in records]
    safe = [rc for rc in rows if not rc[1]["collisions"]] or rows
    return safe[pick([c[a] for _r, c in safe], [c[b] for _r, c in safe], s.weight)][0]


# ---- lqr, alqg ------------------------------------------------------------------------------------------------

def following_cost(s: Settings, results: list[dict]) -> float:
    """J = mean over scenarios of w_d ms(d_err) + w_v ms(v_rel) + w_a ms(a) (+ w_j ms(jerk)) while following,
    + penalties."""
    total = 0.0
    for r in results:
        if r["ms_d_err_m2"] is None:
            total += PENALTY
            continue
        total += s.w_d_err * r["ms_d_err_m2"] + s.w_v_rel * r["ms_v_rel_m2ps2"] + s.w_accel * r["ms_accel_m2ps4"] \
            + (s.w_jerk * r["ms_jerk_m2ps6"] if s.w_jerk else 0.0)
        total += PENALTY * bool(r["collision"])
    return total / len(results)


def _lqr_knobs(s: Settings, base: EcuParams) -> list[Knob]:
    return _with_bounds(s, _lqr_box(base, s))


def _lqr_box(base: EcuParams, s: Settings) -> list[Knob]:
    """The four weights, each within [1/box, box] times the base's (inside the declared ranges), log scale."""
    out = []
    for key in LQR_KEYS:
        v = getattr(base.lqr, key.split(".")[1])
        if v <= 0.0:
            raise UserError(f"'{key}' = {v} in the base parameter set: the descent scales the weights, so each "
                            f"must be above 0")
        d = declared(key)
        out.append(knob(key, max(d.lo, v / s.box_factor), min(d.hi, v * s.box_factor), log=True))
    return out


def sum_constraint(s: Settings, base: EcuParams, p: EcuParams) -> bool:
    """Eq. 32: Q1 + Q2 + Q3 + R >= C, C = alqg.sum_min_fraction times the base's sum."""
    w, w0 = p.lqr, base.lqr
    c = base.alqg.sum_min_fraction * (w0.q_d_err + w0.q_v_rel + w0.q_a_f + w0.r)
    return w.q_d_err + w.q_v_rel + w.q_a_f + w.r >= c - 1e-12


def _values_key(knobs: list[Knob]) -> Callable[[tuple[float, ...]], tuple]:
    """Two points are one candidate when their knobs' (rounded) values are equal."""
    return lambda u: tuple(k.value(x) for k, x in zip(knobs, u))


def _descent(s: Settings, knobs: list[Knob], start: list[float]) -> Optimiser:
    return descend(start, [len(k.choices) for k in knobs], key=_values_key(knobs))


def _alqg_knobs(s: Settings, base: EcuParams) -> list[Knob]:
    return _with_bounds(s, _lqr_box(base, s) + [knob("alqg.estimator")] + [knob(k) for k in ALQG_STRENGTHS])


def degenerate_alqg(base: EcuParams) -> EcuParams:
    """ALQG reduced to LQR: every region's rule off (its boxes the nominal point), no Kalman filter."""
    off = {k.split(".")[1]: 0.0 for k in ALQG_STRENGTHS}
    return dataclasses.replace(base, controller="alqg", alqg=dataclasses.replace(base.alqg, estimator=False, **off))


def _alqg_descent(s: Settings, knobs: list[Knob], start: list[float]) -> Optimiser:
    """Phase 1: the lqr descent on the first four knobs, the rest held where ALQG is LQR, for
    ``lqr_budget`` evaluations, counted as the session counts its own; phase 2: the descent on the rest
    from phase 1's best."""
    n1 = len(LQR_KEYS)
    choices = [len(k.choices) for k in knobs]
    rest = list(start[n1:])
    whole, seen = _values_key(knobs), set()
    x1, f1 = yield from budgeted(descend(start[:n1], choices[:n1], key=lambda u: whole(tuple(u) + tuple(rest)),
                                         seen=seen), s.lqr_budget, lambda u: list(u) + rest)
    yield from budgeted(descend(rest, choices[n1:], fitness_start=f1, seen=seen,
                                key=lambda u: whole(tuple(x1) + tuple(u))), math.inf, lambda u: list(x1) + list(u))


def _lqr_start(base: EcuParams) -> EcuParams:
    return dataclasses.replace(base, controller="lqr")


FOLLOWING_TUNING = ("lead-sinusoidal-noisy", "cut-in-50kph-lead-40kph", "lead-brakes-to-stop-40kph")
FOLLOWING_HELD_OUT = ("stop-and-go-30kph", "cut-in-40kph-lead-30kph", "approach-72kph-lead-50kph")


def _sweep_target(name: str, summary: str, *, knob_key: str, bounds: tuple, costs_: tuple[str, str],
                  tuning: tuple[str, ...], held_out: tuple[str, ...]) -> Target:
    """A one-knob sweep over ``bounds`` (None: the declared end) against two costs of :func:`costs`."""
    return Target(name=name, summary=summary, default_budget=9, default_scenarios=tuning,
                  default_validation=held_out, knobs=lambda s, base: _with_bounds(s, [knob(knob_key, *bounds)]),
                  fitness=_tradeoff_fitness(*costs_), optimiser=_sweep, tradeoff=costs_)


TARGETS: dict[str, Target] = {t.name: t for t in (
    Target(name="fuzzy-pid", summary="throttle fuzzy-PID scaling factors by particle swarm on step responses",
           default_budget=100, default_scenarios=(), default_validation=("cruise-50kph", "lead-sinusoidal-noisy"),
           knobs=_fuzzy_knobs, fitness=step_fitness, optimiser=_pso, uses_steps=True),
    _sweep_target("buffer-zone", "throttle/brake buffer zone h: throttle/brake alternations against accel tracking",
                  knob_key="switching.buffer_mps2", bounds=(0.0, 0.1 * G_MPS2),
                  costs_=("actuator_alternations", "accel_tracking_rms_mps2"),
                  tuning=("lead-sinusoidal-noisy", "stop-and-go-30kph", "approach-72kph-lead-50kph"),
                  held_out=("lead-brakes-to-stop-40kph", "cut-in-40kph-lead-30kph")),
    _sweep_target("t-safety", "CCS/ACC t_safety: mode switches against gap overshoot",
                  knob_key="switching.t_safety", bounds=(None, None), costs_=("ccs_acc_switches", "gap_overshoot_m"),
                  tuning=("lead-sinusoidal-set-speed-77kph", "approach-72kph-lead-50kph", "cut-in-50kph-lead-40kph",
                          "cut-out-40kph-to-50kph"),
                  held_out=("cut-in-30kph-lead-40kph", "cut-out-30kph-to-40kph")),
    Target(name="lqr", summary="LQR weights Q, R by coordinate descent on the following cost",
           default_budget=20, default_scenarios=FOLLOWING_TUNING, default_validation=FOLLOWING_HELD_OUT,
           knobs=_lqr_knobs, fitness=following_cost, optimiser=_descent, feasible=sum_constraint,
           controller="lqr", prepare=_lqr_start),
    Target(name="alqg", summary="ALQG: the lqr descent, then the Kalman filter and each phase-plane region's rule",
           default_budget=32, default_scenarios=FOLLOWING_TUNING, default_validation=FOLLOWING_HELD_OUT,
           knobs=_alqg_knobs, fitness=following_cost, optimiser=_alqg_descent,
           feasible=sum_constraint, controller="alqg", prepare=degenerate_alqg),
)}


def optimiser_settings(s: Settings, t: Target) -> dict:
    """What session.json records of the optimiser, beyond the seed and the budget."""
    if t.optimiser is _pso:
        return {"name": "particle swarm", **dataclasses.asdict(PsoSettings(particles=s.particles)),
                "iterations": math.ceil(s.budget / s.particles)}
    if t.optimiser is _sweep:
        return {"name": "sweep", "points": s.budget, "pick_weight": s.weight}
    return {"name": "coordinate descent", "step": DESCENT_STEP, "min_step": DESCENT_MIN_STEP,
            **({"phase1_budget": s.lqr_budget} if t.optimiser is _alqg_descent else {})}


def target(name: str) -> Target:
    if name not in TARGETS:
        raise UserError(f"unknown calibration target '{name}'; known: {', '.join(TARGETS)}")
    return TARGETS[name]
