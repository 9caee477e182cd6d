"""An optimiser held to a budget: the one place that counts evaluations, so a session and a descent nested
inside another (alqg's phase 1) count them alike.

Optimisers are generators that yield batches of points and receive one fitness per point (None:
infeasible, not evaluated). :func:`budgeted` passes batches through, cut to what the budget
still allows, and stops the optimiser once that many feasible evaluations were made; a cut batch's
missing fitness values go back as None, so the optimiser always receives as many values as it asked
for. Infeasible points cost nothing.
"""

from __future__ import annotations

import math
from typing import Callable, Generator

Batch = list[list[float]]


def budgeted(gen: Generator[Batch, list, object], budget: float,
             widen: Callable[[list[float]], list[float]] = list) -> Generator[Batch, list, tuple]:
    """Drive ``gen`` for at most ``budget`` feasible evaluations (``widen`` makes its points whole when it
    searches part of a space); returns the best (point, fitness) it was given, (None, inf) if none."""
    used, best_x, best_f = 0, None, math.inf
    try:
        batch = next(gen)
        while used < budget:
            asked = len(batch)
            batch = batch[:int(min(asked, budget - used))]
            fits = list((yield [widen(u) for u in batch]))
            for u, f in zip(batch, fits):
                if f is not None:
                    used += 1
                    if f < best_f:
                        best_x, best_f = tuple(u), f
            if used >= budget:
                break
            batch = gen.send(fits + [None] * (asked - len(fits)))
    except StopIteration:
        pass
    gen.close()
    return best_x, best_f
