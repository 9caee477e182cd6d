"""Fuzzy gain scheduling of the throttle PID [report: Throttle Controller, Tables 1-2, eqs. 67-68].

Inputs e * k_fe and de/dt * k_fec, clipped to the universe [-1, 1], each covered by evenly
spaced triangles: 7 for e (NB NM NS ZO PS PM PB), 5 for de/dt (NB NS ZO PS PB). The outputs
u_fp and u_fi have the triangles S, M, B centred at 0, 0.5 and 1 on [0, 1]. A rule fires with
the min of its two memberships (AND); the output is the centroid of the fired rules' output
centres as singletons, their firing-weighted average, which keeps u in [0, 1] and is the usual
fast stand-in for the centroid of the clipped triangles.

The triangles form a partition of unity, so at most 2 x 2 neighbouring rules fire and one
evaluation is a dozen float operations on them. Measured with timeit (CPython 3.11, best of
5): 1.7 us, against 22 us for the same inference over all 35 rules in numpy (membership
vectors, np.minimum.outer, tensordot with the (7, 5, 2) rule array ``RULES``; the tests keep
it as the reference). Not scikit-fuzzy: its ControlSystemSimulation.compute measured 24 ms
per evaluation with changing inputs (0.2 ms only on a repeated, cached input), longer than
our 10 ms tick on its own.
"""

from __future__ import annotations

import numpy as np

from acc_ecu.params import ThrottleParams

E_SETS = ("NB", "NM", "NS", "ZO", "PS", "PM", "PB")
DE_SETS = ("NB", "NS", "ZO", "PS", "PB")
OUT_CENTRES = {"S": 0.0, "M": 0.5, "B": 1.0}

# The report's tables as printed: one row per e set (NB..PB), one column per de/dt set (NB..PB).
TABLE_1_U_FP = ("B B B B B",
                "M B B B M",
                "S M B M S",
                "S S M S S",
                "S M B M S",
                "M B B B M",
                "B B B B B")
TABLE_2_U_FI = ("S S S S S",
                "M S S S M",
                "B M S M B",
                "B B M B B",
                "B M S M B",
                "M S S S M",
                "S S S S S")

# RULES[i, j] = (u_fp, u_fi) output centres of the rule "e is E_SETS[i] and de/dt is DE_SETS[j]".
RULES = np.array([[(OUT_CENTRES[p], OUT_CENTRES[i]) for p, i in zip(rp.split(), ri.split())]
                  for rp, ri in zip(TABLE_1_U_FP, TABLE_2_U_FI)])
_RULE_ROWS = RULES.tolist()  # nested lists of floats: indexing them is far faster than numpy's
E_CENTRES = np.linspace(-1.0, 1.0, len(E_SETS))
DE_CENTRES = np.linspace(-1.0, 1.0, len(DE_SETS))


def _cell(x: float, n_sets: int) -> tuple[int, float]:
    """The left one of the two sets covering x in [-1, 1], and x's membership in the right one."""
    pos = (x + 1.0) * 0.5 * (n_sets - 1)
    i = min(int(pos), n_sets - 2)
    return i, pos - i


def infer(x_e: float, x_de: float) -> tuple[float, float]:
    """(u_fp, u_fi) in [0, 1] for inputs already scaled onto [-1, 1] (clipped here)."""
    i, f = _cell(min(1.0, max(-1.0, x_e)), len(E_SETS))
    j, g = _cell(min(1.0, max(-1.0, x_de)), len(DE_SETS))
    lo, hi = _RULE_ROWS[i], _RULE_ROWS[i + 1]
    w00, w01, w10, w11 = min(1.0 - f, 1.0 - g), min(1.0 - f, g), min(f, 1.0 - g), min(f, g)
    (p00, i00), (p01, i01), (p10, i10), (p11, i11) = lo[j], lo[j + 1], hi[j], hi[j + 1]
    total = w00 + w01 + w10 + w11  # >= 0.5: one set of each input has membership >= 0.5
    return ((w00 * p00 + w01 * p01 + w10 * p10 + w11 * p11) / total,
            (w00 * i00 + w01 * i01 + w10 * i10 + w11 * i11) / total)


class FuzzyGainScheduler:
    """k_p, k_i from e and de/dt, each moving inside its Ziegler-Nichols range (eqs. 67-68).

    From the throttle loop's ultimate gain K_u and period T_u: k_p in [zn_kp_min, zn_kp_max] * K_u,
    k_i in [K_u / (zn_ti_max_tu * T_u), K_u / (zn_ti_min_tu * T_u)].
    """

    def __init__(self, p: ThrottleParams):
        (self.kp_min, self.kp_max), (self.ki_min, self.ki_max) = p.zn_ranges(p.ku_pct_per_mps2, p.tu_s)
        self._p = p

    def gains(self, e_mps2: float, de_mps3: float) -> tuple[float, float]:
        """(k_p in %/(m/s^2), k_i in %/(m/s^2 s)) for the error and its rate."""
        p = self._p
        u_fp, u_fi = infer(e_mps2 * p.k_fe, de_mps3 * p.k_fec)
        s_p, s_i = min(1.0, p.k_fp * u_fp), min(1.0, p.k_fi * u_fi)  # k_f >= 0, u >= 0: only the top can clip
        return (self.kp_min + s_p * (self.kp_max - self.kp_min),
                self.ki_min + s_i * (self.ki_max - self.ki_min))
