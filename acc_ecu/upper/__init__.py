"""Upper controllers: state of the following problem in, desired acceleration out.

Every controller is built once from the parameters and the tick (``build``) and
then stepped as a pure function ``step(x, state) -> (a_des, state)``. Adding a
controller is one module here plus one line in :data:`REGISTRY`.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Protocol

if TYPE_CHECKING:
    from acc_ecu.params import EcuParams


@dataclass(frozen=True, slots=True)
class FollowState:
    """The report's state x = [d_err, v_rel, a_f] (eq. 13) plus what a controller may also want."""

    d_err_m: float   # desired minus actual gap (eq. 10): positive = too close
    v_rel_mps: float  # lead minus own speed (eq. 11)
    a_f_mps2: float   # own acceleration (eq. 12)
    speed_mps: float
    gap_m: float
    u_prev_mps2: float = 0.0  # the desired acceleration the stack applied last tick (after arbitration, limits)
    held: bool = False        # ... but it did not act on the car (standstill brake hold, driver's pedal)


class UpperController(Protocol):
    """Built once (may take up to about a second: designs, tables); ``step`` runs inside the tick.

    ``step`` is called every tick while a target is tracked, whether or not the
    stack ends up following it (cruise may win the arbitration), so estimators
    keep running; the state restarts from ``initial_state()`` when the target
    changes (a new object ID) or the design level of the time gap does.
    """

    name: str

    def initial_state(self) -> Any: ...

    def step(self, x: FollowState, state: Any) -> tuple[float, Any]: ...


def _lazy(module: str, cls: str) -> Callable[["EcuParams", float, float], UpperController]:
    """Import a controller's module only when it is chosen (osqp, filterpy... load only if needed)."""
    def make(params: "EcuParams", tick_s: float, time_gap_s: float) -> UpperController:
        return getattr(importlib.import_module(module), cls)(params, tick_s, time_gap_s)
    return make


REGISTRY: dict[str, Callable[["EcuParams", float, float], UpperController]] = {
    "pid": _lazy("acc_ecu.upper.pid", "PidController"),
    "lqr": _lazy("acc_ecu.upper.lqr", "LqrController"),
    "lqg": _lazy("acc_ecu.upper.lqg", "LqgController"),
    "alqg": _lazy("acc_ecu.upper.alqg", "AlqgController"),
    "mpc": _lazy("acc_ecu.upper.mpc", "MpcController"),
    "qlearn": _lazy("acc_ecu.upper.qlearn", "QlearnController"),
    "robust": _lazy("acc_ecu.upper.robust", "RobustController"),
}


def build(params: "EcuParams", tick_s: float, time_gap_s: float) -> UpperController:
    """The controller named in ``params.controller``, designed for this tick and time gap."""
    return REGISTRY[params.controller](params, tick_s, time_gap_s)
