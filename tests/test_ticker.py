"""Absolute-deadline scheduling, on a simulated clock so the arithmetic is checked exactly."""

from __future__ import annotations

import pytest

from hilbase.ticker import Ticker


class SimClock:
    """A monotonic clock that moves only when slept on or when work is simulated."""

    def __init__(self):
        self.now = 100.0

    def clock(self):
        return self.now

    def sleep(self, s):
        self.now += s + 0.0002  # every wake-up is 0.2 ms late, as a real sleep is


def test_deadlines_do_not_drift_with_late_wake_ups():
    c = SimClock()
    tk = Ticker(0.01, c.clock, c.sleep)
    for k in range(1000):
        assert tk.wait() == pytest.approx(k * 0.01)
        c.now += 0.003  # work
    # 1000 late wake-ups of 0.2 ms would add 0.2 s with relative sleeps; with absolute deadlines none accumulate.
    assert c.now - tk.t0 == pytest.approx(999 * 0.01 + 0.0002 + 0.003, abs=1e-9)
    s = tk.stats.summary()
    assert s["overruns"] == 0 and s["period_mean_ms"] == pytest.approx(10.0, abs=1e-3)
    assert s["lateness_p99_ms"] == pytest.approx(0.2, abs=1e-6)
    assert s["compute_p50_ms"] == pytest.approx(3.0, abs=1e-6)


def test_an_overrun_skips_the_missed_slots_and_is_counted():
    c = SimClock()
    tk = Ticker(0.01, c.clock, c.sleep)
    times = []
    for k in range(10):
        times.append(tk.wait())
        c.now += 0.035 if k == 3 else 0.001  # tick 3 takes 3.5 periods
    assert tk.stats.overruns == 1
    assert times[:4] == pytest.approx([0.0, 0.01, 0.02, 0.03])
    assert times[4] == pytest.approx(0.06)  # slots 0.04 and 0.05 were skipped, not run back to back
    assert times[5] == pytest.approx(0.07)


def test_a_tick_that_runs_into_the_next_deadline_is_an_overrun_without_skipping():
    c = SimClock()
    tk = Ticker(0.01, c.clock, c.sleep)
    times = []
    for k in range(5):
        times.append(tk.wait())
        c.now += 0.015 if k == 1 else 0.001  # tick 1 takes 1.5 periods
    assert tk.stats.overruns == 1
    assert times == pytest.approx([0.0, 0.01, 0.02, 0.03, 0.04])  # late once, nothing skipped
    assert max(tk.stats.lateness_s) == pytest.approx(0.0052)  # 0.2 ms late start + 15 ms work - 10 ms


def test_a_wake_up_a_whole_period_late_is_an_overrun():
    c = SimClock()
    naps = iter([0.0, 0.025])  # the second sleep is descheduled for 25 ms extra

    def sleep(s):
        c.now += s + next(naps, 0.0)
    tk = Ticker(0.01, c.clock, sleep)
    times = [tk.wait() for _ in range(4)]
    assert tk.stats.overruns == 1
    assert times == pytest.approx([0.0, 0.01, 0.04, 0.05])
