"""The monitor's screen, drawn from a :class:`~calibration.monitor.state.Snapshot`: the ECU's signals with trend
lines, the figures per frame id, and with XCP the parameters and their changes.

Everything shown is decoded with the DBC: value names come from its ``VAL_``
tables, so the screen says ``Follow`` where the bus says 3. A value whose
message has not come for :data:`STALE_CYCLES` cycles is dimmed: the monitor
shows the last good value, and that it is old.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass
from typing import TYPE_CHECKING

from rich.console import Console, Group
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from calibration.monitor.state import TARGET_GAP, TREND_S, Snapshot
from dbc import Network

if TYPE_CHECKING:
    from calibration.monitor.tuning import Tuner

BLOCKS = "▁▂▃▄▅▆▇█"
TREND_WIDTH = 32       # characters over TREND_S
MIN_TREND_WIDTH = 8    # ... on a narrow terminal
STALE_CYCLES = 3.0
CHANGES_SHOWN = 8


@dataclass(frozen=True)
class Row:
    """One line of the ECU panel: these signals joined by " / "; the first one's unit, format and trend."""

    label: str
    fields: tuple[tuple[str, str], ...]  # (message, signal)
    unit: str = ""
    fmt: str = "{:.2f}"
    trend: bool = False


ROWS = (
    Row("mode", (("ACC_STATUS", "Mode"),)),
    Row("target", (("ACC_STATUS", "TargetDetected"),)),
    Row("ego speed", (("VEHICLE_STATE", "EgoSpeed"),), "m/s", "{:.2f}", True),
    Row("set speed", (("ACC_STATUS", "SetSpeed"),), "m/s", "{:.1f}", True),
    Row("time gap", (("ACC_STATUS", "TimeGap"),), "s", "{:.2f}", True),
    Row("desired gap", (("ACC_STATUS", "DesiredGap"),), "m", "{:.1f}", True),
    Row("a_des (AccelRequest)", (("ACC_STATUS", "AccelRequest"),), "m/s²", "{:+.2f}", True),
    Row("throttle", (("ACC_THROTTLE", "ThrottleVoltage"), ("ACC_THROTTLE", "ThrottleActive")), "V", "{:.3f}", True),
    Row("brake", (("ACC_BRAKE", "BrakePressure"), ("ACC_BRAKE", "BrakeActive")), "bar", "{:.1f}", True),
    Row("FCW / AEB", (("ACC_STATUS", "FCW"), ("ACC_BRAKE", "EmergencyBrake"))),
    Row("take-over request", (("ACC_STATUS", "TakeOverRequest"),)),
    Row("fault reason", (("ACC_STATUS", "FaultReason"),)),
    Row("fault source", (("ACC_STATUS", "FaultSource"),)),
    Row("input degraded", (("ACC_STATUS", "InputDegraded"),)),
)
TARGET_ROW_AFTER = "desired gap"  # the computed target gap goes beside what the ECU wants it to be


def rows_for(network: Network) -> list[Row]:
    """The rows with only the signals this network defines (another DBC may lack some)."""
    out = []
    for row in ROWS:
        fields = tuple((m, s) for m, s in row.fields if _defines(network, m, s))
        if fields:
            out.append(Row(row.label, fields, row.unit, row.fmt, row.trend and fields[0] == row.fields[0]))
    return out


def trend_keys(rows: list[Row]) -> list[str]:
    """What the receiver keeps a trend of: each trended row's first signal, and the target gap."""
    return [f"{r.fields[0][0]}.{r.fields[0][1]}" for r in rows if r.trend] + [TARGET_GAP]


def _defines(network: Network, message: str, signal: str) -> bool:
    return message in network.names and any(s.name == signal for s in network.message(message).signals)


def sparkline(samples: list[tuple[float, float | None]], t_end: float | None,
              width: int = TREND_WIDTH) -> tuple[str, float | None, float | None]:
    """The last TREND_S before ``t_end`` as ``width`` block characters (the mean of each slot, scaled to the
    span's min..max; a slot without a value is blank), with that min and max of the samples."""
    blank = " " * width, None, None
    if t_end is None:
        return blank
    t0, sums, counts = t_end - TREND_S, [0.0] * width, [0] * width
    lo = hi = None
    for t, v in samples:
        if v is not None and t >= t0:
            i = min(width - 1, int((t - t0) * width / TREND_S))
            sums[i] += v
            counts[i] += 1
            lo = v if lo is None or v < lo else lo
            hi = v if hi is None or v > hi else hi
    if lo is None:
        return blank
    scale = (len(BLOCKS) - 1) / (hi - lo) if hi > lo else 0.0
    line = "".join(BLOCKS[round((s / n - lo) * scale)] if n else " " for s, n in zip(sums, counts))
    return line, lo, hi


class Rates:
    """Frames per second per id over about the last second, from the counts of successive snapshots."""

    def __init__(self, span_s: float = 1.0):
        self.span_s = span_s
        self._history: collections.deque[tuple[float, dict[str, int]]] = collections.deque()

    def update(self, now_s: float, counts: dict[str, int]) -> dict[str, float]:
        h = self._history
        h.append((now_s, counts))
        while len(h) > 2 and now_s - h[1][0] >= self.span_s:
            h.popleft()
        t0, before = h[0]
        dt = now_s - t0
        return {k: (n - before.get(k, 0)) / dt if dt > 0 else 0.0 for k, n in counts.items()}


class View:
    """Draws a snapshot; keeps only the frame-rate history between drawings."""

    def __init__(self, network: Network, rows: list[Row], bus_text: str, other_ids: dict[int, str]):
        """``other_ids``: names for ids the DBC does not define but this bus is known to carry (XCP)."""
        self.network, self.rows, self.bus_text = network, rows, bus_text
        self._other = {f"0x{i:03X}": name for i, name in other_ids.items()}
        self.rates = Rates()
        self._measuring = Console(width=10_000)
        self._choices = {(m.name, s.name): {int(k): str(v) for k, v in s.choices.items()}
                         for m in network.db.messages for s in m.signals if s.choices}

    def render(self, snap: Snapshot, now_s: float, width: int, tuning: Tuner | None = None):
        """Everything for a console ``width`` wide: signals and bus side by side if they fit, else stacked."""
        counts = {**{n: m["frames"] for n, m in snap.messages.items()}, **snap.unknown}
        rates = self.rates.update(now_s, counts)
        signals, bus = self._signals(snap, TREND_WIDTH), self._bus(snap, rates)
        natural = self._width(signals)
        if width >= natural + self._width(bus) + 1:
            grid = Table.grid(padding=(0, 1))
            grid.add_row(signals, bus)
            body = [grid]
        else:  # stacked; on a narrow terminal the trend lines shorten, the values keep their room
            if natural > width:
                signals = self._signals(snap, max(MIN_TREND_WIDTH, TREND_WIDTH - (natural - width)))
            body = [signals, bus]
        parts = [self._header(snap, rates), *body]
        if tuning is not None:
            parts += [self._parameters(tuning), self._changes(tuning)]
        keys = "↑/↓ or k/j select · + / → step up · - / ← step down · q quit" if tuning is not None else "q quit"
        parts.append(Text(keys, style="dim"))
        return Group(*parts)

    def _width(self, renderable) -> int:
        return self._measuring.measure(renderable).maximum

    def _header(self, snap: Snapshot, rates: dict[str, float]) -> Text:
        span = 0.0 if snap.t_first is None else snap.t_last - snap.t_first
        errors = snap.e2e_errors
        text = Text.assemble(("acc-hil monitor", "bold"), f"  {self.bus_text}  ",
                             f"t {span:7.1f} s  {sum(rates.values()):6.0f} frames/s  ",
                             (f"E2E errors {errors}", "red" if errors else ""),
                             f"  frames of ids not in the DBC {sum(snap.unknown.values())}")
        if snap.error is not None:
            text.append(f"  bus lost: {snap.error}", style="bold red")
        return text

    def _signals(self, snap: Snapshot, trend_width: int) -> Panel:
        table = Table(box=None, pad_edge=False, show_header=True, header_style="bold")
        table.add_column("signal", no_wrap=True)
        table.add_column("value", justify="right", no_wrap=True)
        table.add_column(f"last {TREND_S:.0f} s", no_wrap=True, width=trend_width)
        table.add_column("min..max", justify="right", no_wrap=True)
        for row in self.rows:
            table.add_row(*self._row(snap, row, trend_width))
            if row.label == TARGET_ROW_AFTER:
                table.add_row(*self._target_row(snap, row.fmt, trend_width))
        return Panel(table, title="ECU", title_align="left", expand=False)

    def _row(self, snap: Snapshot, row: Row, trend_width: int) -> tuple:
        parts, stale = [], False
        for k, (message, signal) in enumerate(row.fields):
            values = snap.values.get(message)
            if values is None:
                parts.append("—")
                continue
            stale |= self._stale(snap, message)
            parts.append(self._format(message, signal, values[signal], row.fmt, row.unit if k == 0 else ""))
        value = Text(" / ".join(parts), style="dim" if stale else "")
        if not row.trend:
            return Text(row.label), value, "", ""
        message, signal = row.fields[0]
        line, lo, hi = sparkline(snap.trends[f"{message}.{signal}"], snap.t_last, trend_width)
        return Text(row.label), value, Text(line, style="cyan"), _span(lo, hi, row.fmt)

    def _target_row(self, snap: Snapshot, fmt: str, trend_width: int) -> tuple:
        gap = snap.target_gap_m
        value = "none" if gap is None else f"{fmt.format(gap)} m"
        line, lo, hi = sparkline(snap.trends[TARGET_GAP], snap.t_last, trend_width)
        return Text("target gap (in lane)"), Text(value), Text(line, style="cyan"), _span(lo, hi, fmt)

    def _format(self, message: str, signal: str, value: float, fmt: str, unit: str) -> str:
        names = self._choices.get((message, signal))
        if names is not None:
            name = names.get(int(value), str(int(value)))
            return name if len(names) <= 2 else f"{name} ({int(value)})"
        return f"{fmt.format(value)} {unit}".rstrip()

    def _stale(self, snap: Snapshot, message: str) -> bool:
        last = snap.messages[message]["last_t"]
        return last is None or snap.t_last - last > STALE_CYCLES * self.network.cycle_time_s(message)

    def _bus(self, snap: Snapshot, rates: dict[str, float]) -> Panel:
        table = Table(box=None, pad_edge=False, header_style="bold")
        for name, justify in (("id", "left"), ("message", "left"), ("frames", "right"), ("frames/s", "right"),
                              ("crc", "right"), ("counter", "right"), ("range", "right"), ("gaps", "right")):
            table.add_column(name, justify=justify, no_wrap=True)
        for name, m in snap.messages.items():
            errors = [Text(str(m[k]), style="bold red" if m[k] else "")
                      for k in ("crc_errors", "counter_errors", "range_errors")]
            table.add_row(f"0x{m['id']:03X}", name, str(m["frames"]), f"{rates.get(name, 0.0):.0f}", *errors,
                          Text(str(m["gaps"]), style="yellow" if m["gaps"] else ""),
                          style="dim" if not m["frames"] else "")
        for label, n in sorted(snap.unknown.items()):
            name = Text(self._other[label]) if label in self._other else Text("not in the DBC", style="yellow")
            table.add_row(label, name, str(n), f"{rates.get(label, 0.0):.0f}", "", "", "", "")
        return Panel(table, title="bus", title_align="left", expand=False)

    @staticmethod
    def _parameters(tuning: Tuner) -> Panel:
        table = Table(box=None, pad_edge=False, header_style="bold")
        for name, justify in (("", "left"), ("parameter", "left"), ("value", "right"), ("unit", "left"),
                              ("range", "right"), ("step", "right")):
            table.add_column(name, justify=justify, no_wrap=True)
        selected, values = tuning.selected, tuning.values()
        for k, p in enumerate(tuning.offered):
            mark = "▶" if k == selected else ""
            value = values.get(p.name)
            table.add_row(mark, p.name, "?" if value is None else f"{value:.7g}", p.unit,
                          f"{p.lo:g} .. {p.hi:g}", f"{p.step:g}", style="bold" if k == selected else "")
        return Panel(table, title="XCP parameters", title_align="left", expand=False)

    @staticmethod
    def _changes(tuning: Tuner) -> Panel:
        lines = [Text(c.line(), style="red" if c.error else "") for c in tuning.changes()[-CHANGES_SHOWN:]]
        return Panel(Group(*lines) if lines else Text("none yet", style="dim"), title="changes", title_align="left", expand=False)


def _span(lo: float | None, hi: float | None, fmt: str) -> str:
    return "" if lo is None else f"{fmt.format(lo)}..{fmt.format(hi)}"
