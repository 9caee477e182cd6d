"""Constrained linear MPC [report: Model Predictive Control; Real scenario risks], solved with osqp.

The eq. 13 model, ZOH-discretised at a prediction step coarser than the tick
(params.mpc.step_s), is predicted N steps ahead with the lead holding its speed
(w = 0: the ECU does not know the lead's acceleration). Cost: the lqr weights
x'Qx + R u^2 on every step, r_jerk (du/dt)^2, and the LQR Riccati solution at the
prediction step as terminal cost (so the finite horizon approximates the infinite
one LQR solves). Hard limits: u within params.limits, |du/dt| <= jerk_max, the
first move counted from the input applied last tick, over one tick. Soft limit:
gap >= min_gap_fraction * d_des at every predicted step, each step with its own
slack, priced mostly linearly (exact while that price exceeds the constraint's
multiplier; the quadratic part is kept small because large duals slow osqp).

Sparse formulation: the decision vector is [x_1..x_N, u_0..u_{N-1}, s_1..s_N] with
the dynamics as equality rows. P and A are fixed, so osqp factorises them once
here; the state, u_prev and the lead speed enter only q and the bounds, which
each tick changes with ``update``. The condensed form (inputs and slacks only)
has 2.5x fewer variables, but on the same recorded SIL runs, at every fixed rho
we tried, osqp needed either 100-200 iterations a tick on it (lead-sinusoidal-
noisy, rho 0.1) or more than 400 from the standstill states of stop-and-go
(rho 0.01-0.03); the sparse form takes 20-40 a tick, about 4 us each.

Purity: the osqp solver object is built once on the controller and cannot live in
the state. Its warm-start memory, the primal and dual iterates a solve starts
from, is the only thing it would carry between calls; they are in the returned
state instead and handed back with ``warm_start(x, y)`` every call. rho is fixed
(osqp's adaptive rho would carry over too, and by default adapts on a wall-clock
schedule), so the result depends only on (x, state), bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
import osqp
import scipy.linalg
import scipy.sparse as sp

from acc_ecu.params import EcuParams
from acc_ecu.upper import FollowState
from acc_ecu.upper.lqr import lqr_gain
from acc_ecu.upper.model import discrete

NX = 3
OSQP_SETTINGS = dict(verbose=False, warm_starting=True, polishing=False, adaptive_rho=False, rho=1.0,
                     eps_abs=1e-3, eps_rel=1e-3, check_termination=10)

# A solve stopped short hands its iterate on, so a hard QP converges over a few ticks (the LQR output meanwhile).
UNFINISHED = (osqp.SolverStatus.OSQP_MAX_ITER_REACHED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)


@dataclass(frozen=True, slots=True)
class MpcState:
    """What the next solve starts from (arrays are never written to), and how the last step ended."""

    z: np.ndarray | None = None  # decision vector of the last solve, None: cold start
    y: np.ndarray | None = None  # its dual
    status: str = "cold"  # osqp's status of the last solve, or "fallback: <status>" when the LQR gain was used


def _zeros(rows: int, cols: int) -> sp.csc_matrix:
    return sp.csc_matrix((rows, cols))


def _shift(n: int, f: float) -> np.ndarray:
    """A time series on the prediction grid moved on by f steps, linearly interpolated, held at the end."""
    s = (1.0 - f) * np.eye(n) + f * np.eye(n, k=1)
    s[-1, -1] = 1.0
    return s


class MpcController:
    name = "mpc"

    def __init__(self, params: EcuParams, tick_s: float, time_gap_s: float):
        m, w = params.mpc, params.lqr
        n, dt = m.horizon_steps, m.step_s
        self.n, self.tau_s, self.d0_m, self.alpha = n, time_gap_s, params.spacing.d0_m, m.min_gap_fraction
        self.u_lo, self.u_hi = params.limits.a_min_mps2, params.limits.a_max_mps2
        self.du_tick = m.jerk_max_mps3 * tick_s
        self.k_lqr = lqr_gain(params, tick_s, time_gap_s)

        sys = discrete(time_gap_s, params.plant, dt)
        self.a, b = np.asarray(sys.A), np.asarray(sys.B)[:, :1]
        q = w.q_matrix()
        terminal, _, _ = control.dare(self.a, b, q, np.array([[w.r]]))
        diff = sp.eye(n) - sp.eye(n, k=-1)  # row 0 is u_0 alone: u_prev enters through q and the bounds
        self.w_du = m.r_jerk / dt ** 2
        # osqp minimises z'Pz/2 + q'z, hence the factors 2.
        p = 2.0 * sp.block_diag([sp.kron(sp.eye(n - 1), q), terminal, w.r * sp.eye(n) + self.w_du * diff.T @ diff,
                                 m.gap_slack_weight_per_m2 * sp.eye(n)], format="csc")
        self.q0 = np.concatenate([np.zeros(NX * n + n), np.full(n, m.gap_slack_weight_per_m)])
        self.iu0 = NX * n  # index of u_0 in z

        # gap >= alpha d_des with the lead at constant speed v_lead = v + v_rel: from
        # gap_k = tau v_lead + d0 - d_err_k - tau v_rel_k and d_des_k = tau (v_lead - v_rel_k) + d0,
        # d_err_k + (1 - alpha) tau v_rel_k <= (1 - alpha) (tau v_lead + d0), linear in the state.
        c_gap = np.array([[1.0, (1.0 - self.alpha) * time_gap_s, 0.0]])
        # Rows: dynamics -x_k+1 + A x_k + B u_k = 0 (= -A x_0 for k = 0), u limits, rate limits, gap, slack >= 0.
        dynamics = sp.hstack([sp.kron(sp.eye(n), -sp.eye(NX)) + sp.kron(sp.eye(n, k=-1), self.a),
                              sp.kron(sp.eye(n), b), _zeros(NX * n, n)])
        amat = sp.vstack([dynamics,
                          sp.hstack([_zeros(n, NX * n), sp.eye(n), _zeros(n, n)]),
                          sp.hstack([_zeros(n, NX * n), diff, _zeros(n, n)]),
                          sp.hstack([sp.kron(sp.eye(n), c_gap), _zeros(n, n), -sp.eye(n)]),
                          sp.hstack([_zeros(n, NX * n + n), sp.eye(n)])], format="csc")
        du = m.jerk_max_mps3 * dt
        eqs, inf = np.zeros(NX * n), np.full(n, np.inf)
        self.l0 = np.concatenate([eqs, np.full(n, self.u_lo), np.full(n, -du), -inf, np.zeros(n)])
        self.u0 = np.concatenate([eqs, np.full(n, self.u_hi), np.full(n, du), np.zeros(n), inf])
        self.rate0 = NX * n + n  # row of the first move's rate limit
        self.gap_rows = slice(NX * n + 2 * n, NX * n + 3 * n)
        self.solver = osqp.OSQP()
        self.solver.setup(sp.triu(p, format="csc"), self.q0, amat, self.l0, self.u0, max_iter=m.max_iter,
                          **OSQP_SETTINGS)
        # Warm start: the previous plan and its duals moved on by one tick along the coarser grid.
        s = _shift(n, tick_s / dt)
        blocks = np.kron(s, np.eye(NX))
        self.shift_z = scipy.linalg.block_diag(blocks, s, s)
        self.shift_y = scipy.linalg.block_diag(blocks, s, s, s, s)

    def initial_state(self) -> MpcState:
        return MpcState()

    def step(self, x: FollowState, state: MpcState) -> tuple[float, MpcState]:
        x0 = np.array([x.d_err_m, x.v_rel_mps, x.a_f_mps2])
        u_ref = x.u_prev_mps2  # the rate limit counts from the input applied last tick
        q = self.q0.copy()
        q[self.iu0] = -2.0 * self.w_du * u_ref
        l, u = self.l0.copy(), self.u0.copy()
        l[:NX] = u[:NX] = -self.a @ x0
        l[self.rate0], u[self.rate0] = u_ref - self.du_tick, u_ref + self.du_tick
        v_lead = x.speed_mps + x.v_rel_mps
        u[self.gap_rows] = (1.0 - self.alpha) * (self.tau_s * v_lead + self.d0_m)
        self.solver.update(q=q, l=l, u=u)
        if state.z is None:
            self.solver.warm_start(x=np.zeros_like(self.q0), y=np.zeros_like(self.l0))
        else:
            self.solver.warm_start(x=self.shift_z @ state.z, y=self.shift_y @ state.y)
        res = self.solver.solve(raise_error=False)
        if res.info.status_val == osqp.SolverStatus.OSQP_SOLVED:
            a = self._hard_limits(float(res.x[self.iu0]), u_ref)
            return a, MpcState(res.x.copy(), res.y.copy(), res.info.status)
        a = self._hard_limits(-float(self.k_lqr @ x0), u_ref)
        if res.info.status_val in UNFINISHED and np.all(np.isfinite(res.x)):
            return a, MpcState(res.x.copy(), res.y.copy(), f"fallback: {res.info.status}")
        return a, MpcState(status=f"fallback: {res.info.status}")

    def _hard_limits(self, a: float, u_ref: float) -> float:
        """The rate limit, then the acceleration limit (which wins should u_ref lie outside it).

        osqp meets constraints only to its tolerance; this makes the applied move
        meet them exactly, and bounds the LQR fallback the same way.
        """
        a = min(u_ref + self.du_tick, max(u_ref - self.du_tick, a))
        return min(self.u_hi, max(self.u_lo, a))
