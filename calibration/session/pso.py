"""Particle swarm optimisation with an inertia weight that decreases over the iterations.

The report tunes the fuzzy-PID's scaling factors with a "modified particle swarm
optimizer" and says no more; the linearly decreasing inertia weight of Shi and Eberhart
(0.9 to 0.4) is the usual modification, so that is this one. Written here rather than taken
from pyswarms (no release since 2021) because a session needs ask/tell batches (the pool
evaluates a whole swarm at once, and a resumed session replays the optimiser over recorded
results), which is about forty lines.

A generator in unit-cube coordinates: it yields the swarm's positions, one list per
particle, and receives their fitness (lower is better); the caller stops it when the budget
is spent. Deterministic for a seed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Generator, Sequence

import numpy as np


@dataclass(frozen=True, kw_only=True)
class PsoSettings:
    particles: int = 10
    inertia_start: float = 0.9
    inertia_end: float = 0.4
    cognitive: float = 1.5  # c1: pull toward the particle's own best
    social: float = 1.5     # c2: pull toward the swarm's best
    max_speed: float = 0.25  # per iteration, as a fraction of each axis


def pso(dim: int, iterations: int, seed: int, settings: PsoSettings = PsoSettings(),
        start: Sequence[float] | None = None) -> Generator[list[list[float]], list[float | None], None]:
    """Positions of the swarm per iteration, until the caller stops it; the first particle starts at ``start``
    (the base set) if given. The inertia weight falls linearly over ``iterations`` (the budget's worth), then
    stays at its end value. A fitness of None (infeasible) is taken as infinitely bad."""
    rng = np.random.default_rng(seed)
    n, vmax = settings.particles, settings.max_speed
    x = rng.uniform(0.0, 1.0, (n, dim))
    if start is not None:
        x[0] = np.clip(start, 0.0, 1.0)
    v = rng.uniform(-vmax, vmax, (n, dim))
    p_best, p_fit = x.copy(), np.full(n, np.inf)
    it = 0
    while True:
        fit = np.array([np.inf if f is None else f for f in (yield x.tolist())], dtype=float)
        better = fit < p_fit
        p_best[better], p_fit[better] = x[better], fit[better]
        g_best = p_best[int(np.argmin(p_fit))]
        w = settings.inertia_start - (settings.inertia_start - settings.inertia_end) * min(1.0, it / max(iterations - 1, 1))
        r1, r2 = rng.uniform(size=(n, dim)), rng.uniform(size=(n, dim))
        v = np.clip(w * v + settings.cognitive * r1 * (p_best - x) + settings.social * r2 * (g_best - x), -vmax, vmax)
        x = x + v
        out = (x < 0.0) | (x > 1.0)  # clipped at the bounds, and stopped along that axis
        x = np.clip(x, 0.0, 1.0)
        v[out] = 0.0
        it += 1
