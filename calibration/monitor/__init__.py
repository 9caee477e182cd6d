"""`acc-hil monitor`: a live view of the bus, as a measurement window is, and with --xcp a calibration console.

Three threads, so that the view never costs a frame: the receiver
(:mod:`~calibration.monitor.state`) decodes and counts every frame; the main
thread draws a snapshot at ``--refresh-hz`` (:mod:`~calibration.monitor.view`);
the key thread (:mod:`~calibration.monitor.keys`) reads the terminal; with
``--xcp`` a fourth owns the XCP session (:mod:`~calibration.monitor.tuning`).
``--duration`` and ``--json-out`` make it a measurement a script can check:
frames and E2E verdicts per message, exactly as counted.
"""

from __future__ import annotations

import contextlib
import signal
import threading
import time
from pathlib import Path

import click
from rich.console import Console
from rich.live import Live

from a2l.access import xcp_options
from calibration.monitor.keys import Keys
from calibration.monitor.state import BusState, Receiver, Snapshot
from calibration.monitor.tuning import DEFAULT_PARAMS, Tuner, offer
from calibration.monitor.view import View, rows_for, trend_keys
from dbc import Network
from dbc.bus import open_bus, resolve
from embedded_bus.client import node_stats
from hilbase.cli import bus_options, user_errors
from hilbase.errors import UserError
from hilbase.usage import write_json


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@bus_options
@click.option("--dbc", "dbc_path", type=click.Path(dir_okay=False), default=None, help="Network definition.")
@click.option("--refresh-hz", type=click.FloatRange(0.5, 30.0), default=4.0, show_default=True,
              help="How often the view is redrawn (the bus is read continuously whatever this is).")
@click.option("--duration", type=click.FloatRange(0.0, min_open=True), default=None,
              help="Stop after this many seconds (default: until q, Ctrl-C or SIGTERM).")
@click.option("--json-out", type=click.Path(dir_okay=False), default=None,
              help="At exit, write what was counted as JSON: frames and E2E errors per message, unknown ids, "
                   "last values, XCP changes.")
@click.option("--xcp", is_flag=True, help="Attach to the ECU's XCP slave: keys step calibration parameters.")
@click.option("--param", "param_names", multiple=True,
              help=f"With --xcp: a parameter to offer; repeatable. Default: {', '.join(DEFAULT_PARAMS)}.")
@click.option("--step", type=click.FloatRange(0.0, min_open=True), default=None,
              help="With --xcp: the step, in each parameter's own unit. Default: 1 % of its declared range.")
@click.option("--log", "log_path", type=click.Path(dir_okay=False), default=None,
              help="With --xcp: append a line per change (accepted or refused) to this file.")
@xcp_options
@user_errors
def monitor_command(interface, channel, bitrate, dbc_path, refresh_hz, duration, json_out, xcp, param_names, step,
                    log_path, xcp_cmd_id, xcp_res_id, xcp_secret_file):
    """Watch the bus live: the ECU's signals with trend lines, frames/s and E2E errors per frame id.

    Keys: q quits; with --xcp, up/down (k/j) pick a parameter and +/- (right/left) step it through XCP.

    Exit status: 0 ended by q, Ctrl-C, SIGTERM or --duration; 1 the bus went away; 2 bad input, an unreachable
    bus, or with --xcp an ECU that does not answer or refuses access.
    """
    if not xcp and (param_names or step is not None or log_path or xcp_secret_file):
        raise UserError("--param, --step, --log and --xcp-secret-file go with --xcp")
    for path in (json_out, log_path):
        if path is not None and not Path(path).resolve().parent.is_dir():
            raise UserError(f"{Path(path).parent}: no such directory")
    spec = resolve(interface, channel, bitrate)
    network = Network.load(dbc_path)
    offered = offer(param_names or DEFAULT_PARAMS, step) if xcp else []
    rows = rows_for(network)
    state = BusState(network, trend_keys(rows))
    view = View(network, rows, spec.describe(), {xcp_cmd_id: "XCP commands", xcp_res_id: "XCP responses"})
    stop = threading.Event()
    previous_term = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        with contextlib.ExitStack() as stack:
            bus = open_bus(spec)
            stack.callback(bus.shutdown)
            receiver = Receiver(bus, state)  # reading from the start: no backlog while XCP connects
            receiver.start()
            stack.callback(receiver.stop)
            tuner = None
            if xcp:
                log = stack.enter_context(_append(log_path)) if log_path else None
                from calibration.xcp.session import XcpSession  # pyxcp only when asked for
                session = stack.enter_context(XcpSession(spec, cmd_id=xcp_cmd_id, res_id=xcp_res_id,
                                                         secret_file=xcp_secret_file))
                tuner = stack.enter_context(Tuner(session, offered, log))
            t0 = time.monotonic()
            try:
                _watch(view, state, receiver, tuner, stop, refresh_hz, None if duration is None else t0 + duration)
            except KeyboardInterrupt:
                pass
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not cut the clean-up short
            receiver.stop()
            record = _record(spec.describe(), time.monotonic() - t0, state.snapshot(), node_stats(bus), tuner)
            if json_out:
                write_json(json_out, record)
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, previous_term)
    click.echo(f"monitor: {record['frames']} frames in {record['duration_s']:.1f} s "
               f"({record['frames'] / max(record['duration_s'], 1e-9):.0f} frames/s), {record['e2e_errors']} E2E "
               f"errors, {sum(record['unknown'].values())} frames of ids not in the DBC", err=True)
    if record["error"] is not None:
        click.echo(f"error: lost the bus ({spec.describe()}): {record['error']}", err=True)
        return 1
    return 0


def _watch(view: View, state: BusState, receiver: Receiver, tuner: Tuner | None, stop: threading.Event,
           refresh_hz: float, end: float | None) -> None:
    """Draw until q, SIGTERM, the end of --duration or a lost bus; a key redraws at once."""
    wake = threading.Event()

    def on_key(key: str) -> None:
        if key in ("q", "Q"):
            stop.set()
        elif tuner is not None:
            tuner.key(key)
        wake.set()

    console = Console()
    # the alternate screen, as full-screen tools use, on a terminal; elsewhere rich prints the last view once
    with Keys(on_key), Live(console=console, screen=console.is_terminal, auto_refresh=False) as live:
        while True:
            now = time.monotonic()
            live.update(view.render(state.snapshot(), now, console.width, tuner), refresh=True)
            if stop.is_set() or receiver.lost.is_set() or (end is not None and now >= end):
                return
            wake.wait(1.0 / refresh_hz if end is None else min(1.0 / refresh_hz, end - now))
            wake.clear()


@contextlib.contextmanager
def _append(path: str):
    try:
        f = open(path, "a", encoding="utf-8")
    except OSError as e:
        raise UserError(f"cannot write the log {path}: {e.strerror or e}") from None
    with f:
        yield f


def _record(bus: str, elapsed_s: float, snap: Snapshot, node: dict | None, tuner: Tuner | None) -> dict:
    """What the monitor counted, for ``--json-out``: times are the frames' own (when they won the bus)."""
    frames = sum(m["frames"] for m in snap.messages.values()) + sum(snap.unknown.values())
    span = None if snap.t_first is None else snap.t_last - snap.t_first
    return {"bus": bus, "duration_s": elapsed_s, "t_first": snap.t_first, "t_last": snap.t_last,
            "frames": frames, "frames_per_s": frames / span if span else None,
            "e2e_errors": snap.e2e_errors,
            "messages": snap.messages, "unknown": snap.unknown, "last": snap.values,
            "target_gap_m": snap.target_gap_m, "error": snap.error,
            # embedded bus only: how late the monitor read its frames (the figure that shows it keeps up)
            "node": None if node is None else {k: node[k] for k in ("frames_rx", "delivery_ms")},
            "xcp": None if tuner is None else tuner.summary()}
