"""One parameter swept over its bounds against two competing costs, and the pick on their trade-off.

The buffer zone h trades actuator switches (chattering) against acceleration tracking;
t_safety trades CCS/ACC mode switches against gap overshoot. A sweep evaluates evenly spaced
values (in one batch, so the pool runs them all at once); the pick is on the Pareto front of
the two costs: its knee by default, or the best by a user weight (:func:`pick`).
"""

from __future__ import annotations

from typing import Generator, Sequence


def sweep(points: int) -> Generator[list[list[float]], list[float], None]:
    """Evenly spaced unit coordinates, ends included, as one batch."""
    yield [[k / (points - 1)] for k in range(points)] if points > 1 else [[0.5]]


def pareto(a: Sequence[float], b: Sequence[float]) -> list[int]:
    """Indices of the points no other point beats on both costs (ties kept), by ascending a."""
    idx = sorted(range(len(a)), key=lambda i: (a[i], b[i]))
    front, best_b = [], float("inf")
    for i in idx:
        if b[i] < best_b or (front and a[i] == a[front[-1]] and b[i] == b[front[-1]]):
            front.append(i)
            best_b = min(best_b, b[i])
    return front


def _normalised(values: Sequence[float], keep: Sequence[int]) -> dict[int, float]:
    lo, hi = min(values[i] for i in keep), max(values[i] for i in keep)
    return {i: 0.0 if hi == lo else (values[i] - lo) / (hi - lo) for i in keep}


def pick(a: Sequence[float], b: Sequence[float], weight: float = 0.5) -> int:
    """The index chosen on the trade-off: the least w * a + (1 - w) * b over the Pareto front, both
    normalised to [0, 1] over it. With w = 0.5 that is the knee: the front's ends sit at (0, 1) and
    (1, 0), and the point farthest below the chord between them has the least a + b."""
    front = pareto(a, b)
    na, nb = _normalised(a, front), _normalised(b, front)
    return min(front, key=lambda i: (weight * na[i] + (1.0 - weight) * nb[i], i))
