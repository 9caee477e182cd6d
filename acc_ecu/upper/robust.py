"""2-DOF robust controller by pole placement [report: Robust control, eqs. 16-19].

u = C1(s) r - C2(s) y with the report's algorithm for the optimal 2-DOF controller
(its cost eq. 19 weighs tracking error and input equally, so the design has no free
parameter besides the plant):

1. spectral factor: a(-s) a(s) + b(-s) b(s) = d(-s) d(s), d stable;
2. C2 = q/p, the unique strictly proper pole-placement controller with
   a(s) p(s) + b(s) q(s) = d(s)^2, and the feedforward C1 = d/p
   (times the sign of b(0), so that r -> y has unit DC gain: y = sign(b(0)) b/d r).

The plant P = b/a is eq. 13 from a_des to y = d - tau_h v, the gap less the
speed-dependent part of the desired gap (eq. 8), and r is the desired gap less the
same part (= d0), so r - y is the distance error. The speed part belongs to the plant
because the desired gap moves with our own speed; the report's printed
P(s) = (0.12 s + 0.02143) / (s^3 + 0.1429 s^2) has this structure,
K_L/T_L (tau_h s + 1) / (s^2 (s + 1/T_L)). Ours has the opposite sign (more
acceleration, smaller gap). For the report's P this code reproduces its printed d(s)
and all of p, q but two coefficients, which violate the Diophantine identity (misprints).

Both parts share the denominator p, and run as ONE difference equation
p(z) u = n1(z) r - n2(z) y: separate C1 and C2 filters would leave C1's modes outside
the loop, and nothing in the algorithm makes p stable (the report's p(s), as printed, is not). Discretised by Tustin, the
usual emulation of a continuous controller acting on samples: it maps the stable
s-plane onto the unit disc and keeps the frequency response; ZOH assumes the
controller's input is held between samples, which measurements are not (at a 10 ms
tick the two differ by about 1e-6 in the coefficients).

The report rejected this design as too slow (Fig. 7: a 20 m desired-gap step "takes
too much time to converge"). Measured on the ZOH model (tests/test_upper_pid_robust.py's ``model_response``)
(10 ms, tau_h 1.5 s, demand clipped at 0.25 g), against lqr:

- its own plant explains Fig. 7: with the report's P (T_L = 7 s, K_L/T_L = 0.021)
  the r -> y step settles to 5 % in 8.3 s;
- with ours, a desired-gap step is FASTER than lqr: to 5 % in 2.0 s for 1 m (lqr
  6.3 s) and 3.9 s for 20 m (lqr 6.8 s). That is the feedforward C1 = d/p, which
  asks 1 m/s^2 per metre of step at once (lqr 0.35), so any step over 2.5 m saturates;
- but in ACC the reference (d0) never steps; the lead moves, and that only the
  feedback C2 answers, whose closed loop has d's roots twice (slowest -0.76 1/s):
  a 1 m/s lead speed step peaks at 1.0 m of distance error (lqr 0.28 m) and settles
  to 5 % in 6.2 s (lqr 4.4 s). In SIL the lead's 2.5 m/s^2 braking of
  tests/test_upper_pid_robust.py leaves 3.6 m of error (lqr 0.7 m), and the
  sinusoidal lead 1.70 m RMS (lqr 0.54 m): too slow where it matters, as the report found.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from acc_ecu.params import EcuParams, PlantParams
from acc_ecu.upper import FollowState
from acc_ecu.upper.model import continuous, discrete
from hilbase.errors import UserError

_COND_MAX = 1e10  # Sylvester matrix conditioning beyond which a and b count as not coprime


@dataclass(frozen=True)
class Design:
    """Polynomials in s, highest power first: plant b/a, spectral factor d, C1 = sign d/p, C2 = q/p."""

    a: np.ndarray
    b: np.ndarray
    d: np.ndarray
    p: np.ndarray
    q: np.ndarray

    @property
    def ff_sign(self) -> float:
        return float(np.sign(self.b[-1]))


def plant(time_gap_s: float, p: PlantParams) -> tuple[np.ndarray, np.ndarray]:
    """(a, b) of P = b/a from a_des to y = d - tau_h v: minus eq. 13's u -> d_err."""
    tf = control.ss2tf(continuous(time_gap_s, p)[0, 0])
    num, den = -tf.num[0][0], tf.den[0][0]
    num = np.trim_zeros(np.where(np.abs(num) < 1e-12 * np.max(np.abs(num)), 0.0, num), "f")  # ss2tf round-off
    return den / den[0], num / den[0]


def _mirror(c: np.ndarray) -> np.ndarray:
    """c(-s) from c(s)."""
    return c * (-1.0) ** np.arange(len(c) - 1, -1, -1)


def spectral_factor(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Step 1: the stable d with d(-s) d(s) = a(-s) a(s) + b(-s) b(s) (numpy has no polynomial spectral factorisation)."""
    even = np.polyadd(np.polymul(_mirror(a), a), np.polymul(_mirror(b), b))
    roots = np.roots(even)
    if np.min(np.abs(roots.real)) < 1e-9:
        raise UserError("robust: a(s) and b(s) share a root on the imaginary axis; no stable spectral factor")
    return np.real(np.poly(roots[roots.real < 0.0])) * np.sqrt(abs(even[0]))


def solve_diophantine(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Step 2: p (degree n) and q (degree n - 1) with a p + b q = c (degree 2n), via the Sylvester matrix.

    Written out because neither numpy nor python-control solves polynomial Diophantine equations.
    """
    n = len(a) - 1
    b_n = np.concatenate([np.zeros(n + 1 - len(b)), b])
    m = np.zeros((2 * n + 1, 2 * n + 1))
    for j in range(n + 1):
        m[j:j + n + 1, j] = a  # column j: a * s^(n - j)
    for j in range(n):
        m[j + 1:j + n + 2, n + 1 + j] = b_n  # column n + 1 + j: b * s^(n - 1 - j)
    if np.linalg.cond(m) > _COND_MAX:
        raise UserError("robust: a(s) and b(s) are not coprime (tau_h = T_L cancels the lag pole); "
                        "eq. 16 needs them coprime: change plant.t_l_s or the time gap")
    x = np.linalg.solve(m, c)
    return x[:n + 1], x[n + 1:]


def design(a: np.ndarray, b: np.ndarray) -> Design:
    """The report's algorithm, steps 1 and 2."""
    d = spectral_factor(a, b)
    p, q = solve_diophantine(a, b, np.polymul(d, d))
    return Design(a, b, d, p, q)


class RobustController:
    name = "robust"

    def __init__(self, params: EcuParams, tick_s: float, time_gap_s: float):
        self.time_gap_s = time_gap_s
        self.design = dz = design(*plant(time_gap_s, params.plant))
        c1 = control.c2d(control.tf(dz.ff_sign * dz.d, dz.p), tick_s, method="tustin")
        c2 = control.c2d(control.tf(dz.q, dz.p), tick_s, method="tustin")
        den, n1, n2 = c1.den[0][0], c1.num[0][0], c2.num[0][0]
        assert np.allclose(den, c2.den[0][0]) and len(n1) == len(n2) == len(den)  # same p, same bilinear map
        # The plant's ZOH model (output y = -d_err) closed by C2; the controller itself must be stable too,
        # since it runs open loop whenever the stack clips its demand or cruise wins the min-select.
        plant_z = -discrete(time_gap_s, params.plant, tick_s)[0, 0]
        self.closed_loop_poles = control.feedback(plant_z, control.tf(n2, den, tick_s)).poles()
        worst = max(np.max(np.abs(self.closed_loop_poles)), np.max(np.abs(np.roots(den))))
        if worst >= 1.0:
            raise UserError(f"robust: the design for tau_h = {time_gap_s} s, tick {tick_s} s is unstable "
                            f"(pole magnitude {worst:.6f}); check plant.k_l, plant.t_l_s")
        self.n_r = tuple(float(v) for v in n1 / den[0])
        self.n_y = tuple(float(-v) for v in n2 / den[0])
        self.den_past = tuple(float(v) for v in den[1:] / den[0])

    def initial_state(self) -> None:
        return None  # filled on the first step from the measurement: see step

    def step(self, x: FollowState, state) -> tuple[float, tuple]:
        """p(z) u = n1(z) r - n2(z) y; state = (past r, past y, past u), newest first."""
        speed_part = self.time_gap_s * x.speed_mps
        y = x.gap_m - speed_part
        r = x.gap_m + x.d_err_m - speed_part  # the desired gap less its speed part: d0
        if state is None:  # a new target: at rest holding the gap it is at, then the reference steps to d_des
            k = len(self.den_past)
            state = ((y,) * k, (y,) * k, (0.0,) * k)
        rs, ys, us = (r, *state[0]), (y, *state[1]), state[2]
        u = (sum(c * v for c, v in zip(self.n_r, rs)) + sum(c * v for c, v in zip(self.n_y, ys))
             - sum(c * v for c, v in zip(self.den_past, us)))
        return u, (rs[:-1], ys[:-1], (u, *us[:-1]))
