"""Upper controllers: state of the following problem in, desired acceleration out.

Every controller is built once from the parameters and the tick (``build``) and
then stepped as a pure function ``step(x, state) -> (a_des, state)``. Adding a
controller is one module here plus one line in :data:`REGISTRY`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Protocol

from acc_ecu.params import EcuParams


@dataclass(frozen=True, slots=True)
class FollowState:
    """The report's state x = [d_err, v_rel, a_f] (eq. 13) plus what a controller may also want."""

    d_err_m: float   # desired minus actual gap (eq. 10): positive = too close
    v_rel_mps: float  # lead minus own speed (eq. 11)
    a_f_mps2: float   # own acceleration (eq. 12)
    speed_mps: float
    gap_m: float


class UpperController(Protocol):
    name: str

    def initial_state(self) -> Any: ...

    def step(self, x: FollowState, state: Any) -> tuple[float, Any]: ...


def _lqr(params: EcuParams, tick_s: float, time_gap_s: float) -> UpperController:
    from acc_ecu.upper.lqr import LqrController
    return LqrController(params, tick_s, time_gap_s)


REGISTRY: dict[str, Callable[[EcuParams, float, float], UpperController]] = {
    "lqr": _lqr,
}


def build(params: EcuParams, tick_s: float, time_gap_s: float) -> UpperController:
    """The controller named in ``params.controller``, designed for this tick and time gap."""
    return REGISTRY[params.controller](params, tick_s, time_gap_s)
