"""ALQG [report: Phase-plant method; ALQG based on coefficient descent, eqs. 31-34].

Time-varying LQG: the LQR gain on Kalman-filtered states (the lqg controller's
filter), with weights Q = diag(Q1, Q2, Q3), R chosen every tick for the current
state:

1. The estimated state is placed in the phase plane (x: v_rel, y: d_err) in one
   of the report's nine regions or the dead zone (:func:`classify`).
2. The region's rule (:data:`RULES`) gives a box on (Q1, Q2, Q3, R), its levels' factors
   raised to the region's strength (1 as declared, 0 the nominal point: the calibration tunes
   each region through it); with the sum constraint Q1 + Q2 + Q3 + R >= C (eq. 32; the
   report's "Q1+Q1+Q1" is a typo).
3. Coordinate descent (eqs. 33-34), warm-started from last tick's weights, finds
   the grid point of that box minimising the horizon cost J (eq. 31) from the
   current state.
4. The gain follows the chosen point's gain through a first-order low-pass, so
   a region change never steps the acceleration request.

The cost J. Evaluated with each candidate's own weights, J is not comparable
between candidates: lower weights always cost less (the report's reason for
the sum constraint), and since the gain is invariant to scaling all weights,
the constrained minimum of such a J would only say in which units the present
state looks cheapest. So J here is one yardstick for every candidate: the N-step
closed-loop cost from the current state, x = A_cl^k x0, of the candidate's
gain, weighed with the nominal (lqr) weights. The boxes carry the report's
rules (what the region allows), the descent picks within them the gain that
regulates this state best by the nominal measure, and the sum constraint, as
in the report, keeps it from reaching the nominal gain through the boxes' low
corners (all weights low at once, R low included, is nominal again). The 1/N
of eq. 31 does not change the minimiser and is left out.

Precomputed per distinct box (at start-up): the gain at each of n^4 log-spaced
grid points (``control.dlqr`` on the ZOH model) and the quadratic form
M = sum_{k<N} (A_cl^k)' (Q_nom + K' R_nom K) A_cl^k, so J(x) = x' M x is a dot
product with the six monomials of x and the descent is a few such lookups.
Coordinate descent stops where no single weight improves J; on the sum
constraint that can be short of the grid's best point (which may need two
weights moved at once), by a few per cent of J at most.

Phase plane. The report's distance error is d - d_des (positive = too far,
"which ensures the safety"); ours is d_err = d_des - d (positive = too close).
With b_d = d_err_band_m and b_v = v_rel_band_mps, in our signs:

                                  v_rel > +b_v   |v_rel| <= b_v   v_rel < -b_v
    too far,     d_err < -b_d          #1             #2              #3
    about right, |d_err| <= b_d        #7             #8              #9
    too close,   d_err > +b_d          #4             #5              #6

This is the layout its text implies (figure 9 is lost): lead accelerates, #8 ->
#7 -> #1 ("the only result is increase of distance error"); lead brakes, #8 ->
#9 -> #6, "both distance error and relative velocity negative" (too close and
closing); a cut-in lands in #4 (lead faster) or #6. The dead zone is the band
|d_err| < delta of the report, but only inside #8: across all of v_rel it would
hold the output gentle while the lead brakes at the right gap, exactly where
the report wants the fastest response (#9). Its "constrain all controller
output" is done with the weights (R larger), not by clamping u: following a
lead that speeds up and slows down needs u near the lead's acceleration even
at zero error, and a clamp would let the error grow until the zone is left.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from enum import Enum, IntEnum

import control
import numpy as np

from acc_ecu.params import AlqgParams, EcuParams, LqrParams, PlantParams
from acc_ecu.upper import FollowState
from acc_ecu.upper.lqg import LqgState, StateEstimator
from acc_ecu.upper.lqr import feedback
from acc_ecu.upper.model import discrete
from hilbase.errors import UserError


class Region(IntEnum):
    """The report's phase-plane states #1-#9, and the dead zone inside #8 as 0."""

    DEAD_ZONE = 0
    R1 = 1
    R2 = 2
    R3 = 3
    R4 = 4
    R5 = 5
    R6 = 6
    R7 = 7
    R8 = 8
    R9 = 9


_LAYOUT = ((Region.R1, Region.R2, Region.R3),   # too far
           (Region.R7, Region.R8, Region.R9),   # about right
           (Region.R4, Region.R5, Region.R6))   # too close; columns: lead faster, level, closing


class Level(Enum):
    """A box on one weight, as factors [lo, hi] of its nominal value (calibrated in AlqgParams)."""

    LOWEST = "lowest"
    LOWER = "lower"
    NOMINAL = "nominal"
    HIGHER = "higher"


L, N, H = Level.LOWER, Level.NOMINAL, Level.HIGHER
RULES: dict[Region, tuple[Level, Level, Level, Level]] = {
    # (Q1 on d_err, Q2 on v_rel, Q3 on a_f, R on a_des), numbered as the report's rules
    Region.R8: (N, N, H, N),               # 1: steady state (the report's "#9" there is #8): Q3 larger
    Region.DEAD_ZONE: (N, N, H, H),        # 2: still steady, and "constrain all controller output": R larger
    Region.R1: (L, L, N, N),               # 3: too far, safe: Q1, Q2 smaller, no full throttle on a new target
    Region.R2: (L, L, N, N),
    Region.R3: (L, L, N, N),
    Region.R9: (N, N, L, N),               # 4: closing at the right gap: Q3 small, respond quickly
    Region.R6: (N, N, Level.LOWEST, N),    # 4: too close and closing, the most dangerous: Q3 smaller still
    Region.R4: (L, L, N, N),               # 5: lead faster: no hard accelerating or braking
    Region.R5: (L, L, N, N),
    Region.R7: (L, L, N, N),
}
del L, N, H


def classify(d_err_m: float, v_rel_mps: float, p: AlqgParams) -> Region:
    """The phase-plane region of a state (module docstring: layout and sign convention)."""
    row = 0 if d_err_m < -p.d_err_band_m else (2 if d_err_m > p.d_err_band_m else 1)
    col = 0 if v_rel_mps > p.v_rel_band_mps else (2 if v_rel_mps < -p.v_rel_band_mps else 1)
    region = _LAYOUT[row][col]
    return Region.DEAD_ZONE if region == Region.R8 and abs(d_err_m) < p.dead_zone_m else region


def monomials(x: np.ndarray) -> np.ndarray:
    """The six products of x such that x' M x = m . monomials(x) for m = :func:`packed` M."""
    return np.array([x[0] * x[0], x[1] * x[1], x[2] * x[2], x[0] * x[1], x[0] * x[2], x[1] * x[2]])


def packed(m: np.ndarray) -> np.ndarray:
    """Symmetric (..., 3, 3) forms as (..., 6) coefficients of :func:`monomials`."""
    return np.stack([m[..., 0, 0], m[..., 1, 1], m[..., 2, 2],
                     2 * m[..., 0, 1], 2 * m[..., 0, 2], 2 * m[..., 1, 2]], axis=-1)


@dataclass(frozen=True)
class WeightTable:
    """One box gridded: up to n log-spaced values per weight (one where the box is a point), and at every
    grid point its gain and J's form."""

    axes: tuple[np.ndarray, ...]  # 4 arrays: the values of Q1, Q2, Q3, R
    gains: np.ndarray     # (n1, n2, n3, n4, 3)
    cost: np.ndarray      # (n1, n2, n3, n4, 6): J(x) = cost[i] . monomials(x)
    feasible: np.ndarray  # (n1, n2, n3, n4): the sum constraint holds

    def weights(self, idx: tuple[int, ...]) -> tuple[float, ...]:
        return tuple(float(a[i]) for a, i in zip(self.axes, idx))

    def cost_at(self, idx: tuple[int, ...], x: np.ndarray) -> float:
        return float(self.cost[idx] @ monomials(x))

    def start(self, weights: tuple[float, ...]) -> tuple[int, ...]:
        """The warm start: the nearest grid point (in log) to ``weights``, or, if that breaks the
        sum constraint, the box's upper corner (feasible, checked at build)."""
        idx = tuple(int(np.argmin(np.abs(np.log(a) - np.log(w)))) for a, w in zip(self.axes, weights))
        return idx if self.feasible[idx] else tuple(a.size - 1 for a in self.axes)


def weight_table(box: np.ndarray, g: np.ndarray, h: np.ndarray, q_nom: np.ndarray, r_nom: float,
                 horizon_steps: int, sum_min: float, n: int) -> WeightTable:
    """Grid the box (4 rows [lo, hi]) and design every point: gain, closed loop, N-step cost form."""
    axes = tuple(np.array([lo]) if lo == hi else np.geomspace(lo, hi, n) for lo, hi in box)
    w = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 4)
    k = np.array([np.asarray(control.dlqr(g, h, np.diag(v[:3]), v[3:, None])[0]).ravel() for v in w])
    a_cl = g[None] - h[None] @ k[:, None, :]
    stage = q_nom[None] + r_nom * k[:, :, None] * k[:, None, :]
    # sum_{k<N} (A^k)' W A^k for all grid points at once (Horner: M <- W + A' M A, N times);
    # scipy's Lyapunov solvers take one matrix at a time, and this is N batched 3x3 products.
    m = np.zeros_like(a_cl)
    a_t = a_cl.transpose(0, 2, 1)
    for _ in range(horizon_steps):
        m = stage + a_t @ m @ a_cl
    shape = tuple(a.size for a in axes)
    arrays = (*axes, k.reshape(*shape, 3), packed(m).reshape(*shape, 6), (w.sum(axis=1) >= sum_min).reshape(shape))
    for a in arrays:
        a.setflags(write=False)  # shared by every controller built from the cache
    return WeightTable(arrays[:4], *arrays[4:])


def descend(table: WeightTable, x: np.ndarray, start: tuple[int, ...], max_sweeps: int) -> tuple[int, ...]:
    """Coordinate descent (eqs. 33-34) on the grid from a feasible start: each weight in turn moves
    to its best feasible value with the others held; stop after a sweep that moves nothing."""
    mono = monomials(x)
    idx = list(start)
    for _ in range(max_sweeps):
        moved = False
        for axis in range(4):
            line = tuple(slice(None) if a == axis else i for a, i in enumerate(idx))
            j = np.where(table.feasible[line], table.cost[line] @ mono, np.inf)
            best = int(np.argmin(j))
            if j[best] < j[idx[axis]]:
                idx[axis], moved = best, True
        if not moved:
            break
    return tuple(idx)


@functools.lru_cache(maxsize=16)
def design(p: AlqgParams, w: LqrParams, plant: PlantParams, tick_s: float,
           time_gap_s: float) -> dict[Region, WeightTable]:
    """Every region's table; regions with the same rule share one. Cached: the design is a pure
    function of these, and a comparison runs many scenarios on one calibration."""
    nominal = np.array([w.q_d_err, w.q_v_rel, w.q_a_f, w.r])
    if nominal.min() <= 0.0:
        raise UserError("alqg scales the lqr weights, so every one must be positive: "
                        f"lqr q_d_err, q_v_rel, q_a_f, r = {nominal.tolist()}")
    sys = discrete(time_gap_s, plant, tick_s)
    g, h = np.asarray(sys.A), np.asarray(sys.B)[:, :1]
    factors = {Level.LOWEST: (p.lowest_lo, p.lowest_hi), Level.LOWER: (p.lower_lo, p.lower_hi),
               Level.NOMINAL: (p.nominal_lo, p.nominal_hi), Level.HIGHER: (p.higher_lo, p.higher_hi)}
    sum_min = p.sum_min_fraction * nominal.sum()
    steps = max(1, round(p.horizon_s / tick_s))
    tables: dict[tuple, WeightTable] = {}
    out = {}
    for region, levels in RULES.items():
        s = strength(p, region)
        box = np.array([[lo ** s, hi ** s] for lo, hi in (factors[lv] for lv in levels)]) * nominal[:, None]
        key = tuple(box.ravel())  # regions with the same rule and strength share one table
        if key not in tables:
            if box.max(axis=1).sum() < sum_min:
                raise UserError(f"alqg: no weights in the box {box.tolist()} reach the sum constraint "
                                f"C = {sum_min:.3g} (sum_min_fraction); raise the levels or lower it")
            tables[key] = weight_table(box, g, h, np.diag(nominal[:3]), nominal[3], steps, sum_min, p.grid_points)
        out[region] = tables[key]
    return out


def strength(p: AlqgParams, region: Region) -> float:
    """How strongly the region's rule acts (``AlqgParams.r1_strength`` ...)."""
    return p.dead_zone_strength if region is Region.DEAD_ZONE else getattr(p, f"r{int(region)}_strength")


@dataclass(frozen=True, slots=True)
class AlqgState:
    kf: LqgState | None                       # the Kalman filter's estimate and covariance (None: no filter)
    weights: tuple[float, float, float, float]  # (Q1, Q2, Q3, R) chosen last tick: the next warm start
    gain: tuple[float, float, float] | None   # the low-passed gain in use (None before the first tick)


class AlqgController:
    name = "alqg"

    def __init__(self, params: EcuParams, tick_s: float, time_gap_s: float):
        self.p, w = params.alqg, params.lqr
        self.nominal = (w.q_d_err, w.q_v_rel, w.q_a_f, w.r)
        self.tables = design(self.p, w, params.plant, tick_s, time_gap_s)
        self.alpha = 1.0 - math.exp(-tick_s / self.p.switch_time_constant_s)
        self.kf = StateEstimator(params, tick_s, time_gap_s) if self.p.estimator else None

    def initial_state(self) -> AlqgState:
        return AlqgState(None, self.nominal, None)

    def step(self, x: FollowState, state: AlqgState) -> tuple[float, AlqgState]:
        if self.kf is None:
            kf, xe = None, (x.d_err_m, x.v_rel_mps, x.a_f_mps2)
        else:
            kf = self.kf.step(x, state.kf)
            xe = tuple(float(v) for v in kf.x)
        table = self.tables[classify(xe[0], xe[1], self.p)]
        idx = descend(table, np.asarray(xe), table.start(state.weights), self.p.max_sweeps)
        target = table.gains[idx]
        if state.gain is None:
            gain = tuple(float(v) for v in target)
        else:  # a gain that does not change stays bit for bit what it was
            a = self.alpha
            gain = tuple(g + a * (float(t) - g) for g, t in zip(state.gain, target))
        return feedback(gain, *xe), AlqgState(kf, table.weights(idx), gain)
