"""Coordinate descent within a box [report eqs. 33-34, as the lqr/alqg sessions use it].

One coordinate at a time: its two neighbours at the present step (unit-cube coordinates, so
a log-scaled knob steps by a factor) are evaluated together, and the better one is taken if
it improves on the present point; a choice knob tries its other values instead. After a sweep
that moved nothing, the step halves; the descent ends below ``min_step`` or when the caller
stops it (the budget). A candidate is never proposed twice. Infeasible candidates (the caller's
constraints, e.g. the sum constraint of eq. 32) come back as None: they cost nothing and never
win.

A generator: it yields batches of points and receives their fitness (None: infeasible).
"""

from __future__ import annotations

from typing import Callable, Generator, Hashable, Sequence

Point = tuple[float, ...]
DESCENT_STEP, DESCENT_MIN_STEP = 0.25, 1 / 64  # of the unit interval: a factor of 10^0.5 on a 100x log box


def descend(start: Sequence[float], choices: Sequence[int], step: float = DESCENT_STEP,
            min_step: float = DESCENT_MIN_STEP,
            fitness_start: float | None = None, key: Callable[[Point], Hashable] = lambda x: x,
            seen: set | None = None) -> Generator[list[list[float]], list[float | None], None]:
    """From ``start`` (evaluated first unless ``fitness_start`` is given); ``choices[i]`` > 0: axis i is a
    choice among that many values (unit cell centres), else continuous. ``key`` says when two points are the
    same candidate (the caller rounds values, so nearby points can be), ``seen`` the keys already evaluated
    (shared between descents over parts of one space)."""
    x: Point = tuple(float(u) for u in start)
    seen = set() if seen is None else seen
    seen.add(key(x))
    f = fitness_start
    if f is None:
        (f,) = yield [list(x)]
        if f is None:
            raise ValueError("the descent's start point is infeasible")
    while step >= min_step:
        moved = False
        for axis in range(len(x)):
            cands = []
            for c in _neighbours(x, axis, step, choices[axis]):
                if key(c) not in seen:
                    seen.add(key(c))
                    cands.append(c)
            if not cands:
                continue
            fits = yield [list(c) for c in cands]
            ok = [(fc, c) for fc, c in zip(fits, cands) if fc is not None]
            if ok:
                best_f, best = min(ok, key=lambda p: p[0])
                if best_f < f:
                    x, f, moved = best, best_f, True
        if not moved:
            step /= 2.0


def _neighbours(x: Point, axis: int, step: float, n_choices: int) -> list[Point]:
    if n_choices > 0:
        cells = [(k + 0.5) / n_choices for k in range(n_choices)]
        return [x[:axis] + (u,) + x[axis + 1:] for u in cells if abs(u - x[axis]) > 1e-12]
    out = []
    for u in (x[axis] - step, x[axis] + step):
        u = min(1.0, max(0.0, u))
        if abs(u - x[axis]) > 1e-12:
            out.append(x[:axis] + (u,) + x[axis + 1:])
    return out
