"""Signal conditioning for the lower controllers: low-passes, the car's expected response, the limiter."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.linalg import expm


class LowPass2State(NamedTuple):
    y: float       # filtered value
    y_dot: float   # its rate


class LowPass2:
    """The report's 2nd-order low-pass on a_des, wn^2 / (s^2 + 2 zeta wn s + wn^2), so the
    throttle and brake do not act on every small change of the demand.

    Discretised exactly for an input held over the tick (zero-order hold): the matrix
    exponential is taken once here, a tick is then four multiply-adds, and the output equals
    the continuous filter's at every sample time, whatever the tick.
    """

    def __init__(self, wn_rad_s: float, zeta: float, tick_s: float):
        m = np.zeros((3, 3))
        m[0, 1] = 1.0
        m[1, :] = -wn_rad_s ** 2, -2.0 * zeta * wn_rad_s, wn_rad_s ** 2
        phi = expm(m * tick_s)  # [[Ad, Bd], [0, 1]]
        self._c = tuple(float(x) for x in phi[:2, :].ravel())

    @staticmethod
    def initial_state(y0: float) -> LowPass2State:
        """At rest at ``y0``: engaging with y0 = the present value gives no jump."""
        return LowPass2State(y0, 0.0)

    def step(self, x: float, s: LowPass2State) -> tuple[float, LowPass2State]:
        """Hold ``x`` for one tick; the filtered value at the end of it."""
        a, b, c, d, e, f = self._c
        y, y_dot = a * s.y + b * s.y_dot + c * x, d * s.y + e * s.y_dot + f * x
        return y, LowPass2State(y, y_dot)


class LowPass1:
    """First-order low-pass y += dt / (tau + dt) * (x - y) on the measured acceleration, whose
    CAN noise would otherwise go straight into the PID; tau = 0 passes it through."""

    def __init__(self, tau_s: float, tick_s: float):
        self._k = tick_s / (tau_s + tick_s)

    def step(self, x: float, y: float | None) -> float:
        """The new filtered value (also the state); ``y`` None starts at ``x``."""
        return x if y is None else y + self._k * (x - y)


DelayLagState = tuple[tuple[float, ...], float]  # the delay line, oldest first, and the lag's output


class DelayLag:
    """Dead time of whole ticks, then a first-order lag: the response of the car the ECU expects."""

    def __init__(self, delay_s: float, lag_s: float, tick_s: float):
        self._n = round(delay_s / tick_s)
        self._lpf = LowPass1(lag_s, tick_s)

    def initial_state(self, y0: float) -> DelayLagState:
        """At rest at ``y0``."""
        return (y0,) * self._n, y0

    def step(self, x: float, s: DelayLagState) -> tuple[float, DelayLagState]:
        line, y = s
        if line:
            line, x = line[1:] + (x,), line[0]
        y = self._lpf.step(x, y)
        return y, (line, y)


def limit(x: float, prev: float, max_step: float, hi: float) -> float:
    """``x`` moved at most ``max_step`` from ``prev`` (rate limit) and kept in [0, hi].

    The bounds win over the rate: a command is never outside them, even the tick after
    ``hi`` dropped below ``prev`` (emergency braking handing back to comfort braking).
    """
    return min(hi, max(0.0, prev - max_step, min(prev + max_step, x)))

