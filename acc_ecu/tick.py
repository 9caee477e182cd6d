"""The ECU's tick: declared once here, in seconds; the command lines take milliseconds and convert at the edge."""

from __future__ import annotations

import click

from hilbase.errors import UserError

TICK_MIN_S, TICK_MAX_S = 0.010, 0.020  # the ACC stack is designed and tested for 10-20 ms
DEFAULT_TICK_S = 0.010


def check_tick(tick_s: float) -> float:
    """``tick_s`` if it is in the ECU's range, else a UserError naming the range."""
    if not TICK_MIN_S - 1e-12 <= tick_s <= TICK_MAX_S + 1e-12:
        raise UserError(f"tick {tick_s * 1e3:g} ms is out of range [{TICK_MIN_S * 1e3:g}, {TICK_MAX_S * 1e3:g}] ms")
    return tick_s


def tick_option(f):
    """``--tick-ms`` for every command that runs the ECU; the command receives ``tick_s`` in seconds."""
    return click.option("--tick-ms", "tick_s", type=click.IntRange(round(TICK_MIN_S * 1e3), round(TICK_MAX_S * 1e3)),
                        default=round(DEFAULT_TICK_S * 1e3), show_default=True,
                        callback=lambda _ctx, _param, ms: ms / 1e3,
                        help=f"ECU tick in ms ({TICK_MIN_S * 1e3:g}-{TICK_MAX_S * 1e3:g}).")(f)
