"""``acc-hil xcp``: calibrate and measure the running ECU over XCP on CAN, as INCA or CANape would.

The group takes the bus options of every command (``-i/-c/-b``; the embedded bus
of a running ``acc-hil run`` is the ``-i embedded -c HOST:PORT`` it prints) and
the XCP ids and secret; ``a2l`` and ``list`` need no bus.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from a2l.access import xcp_options
from a2l.layout import LAYOUT, Characteristic
from a2l.writer import a2l_text
from acc_ecu.params import load_params
from acc_ecu.tick import tick_option
from calibration.xcp import measure as measuring
from calibration.xcp.session import PAGES, XcpSession
from dbc.bus import resolve
from hilbase import params as hparams
from hilbase.cli import bus_options, user_errors
from hilbase.errors import UserError
from hilbase.usage import write_text


@click.group("xcp")
@bus_options
@xcp_options
@click.option("--timeout", "timeout_s", type=click.FloatRange(0.05, 30.0), default=1.0, show_default=True,
              help="Seconds to wait for each XCP answer.")
@click.pass_context
def xcp(ctx, interface, channel, bitrate, xcp_cmd_id, xcp_res_id, xcp_secret_file, timeout_s):
    """Live calibration and measurement of the running ECU over XCP on CAN (pyxcp as the master)."""
    ctx.obj = {"bus": (interface, channel, bitrate), "cmd_id": xcp_cmd_id, "res_id": xcp_res_id,
               "secret_file": xcp_secret_file, "timeout_s": timeout_s}


def _session_kwargs(ctx) -> dict:
    o = ctx.obj
    return {"spec": resolve(*o["bus"]), "cmd_id": o["cmd_id"], "res_id": o["res_id"],
            "secret_file": o["secret_file"], "timeout_s": o["timeout_s"]}


def _session(ctx) -> XcpSession:
    return XcpSession(**_session_kwargs(ctx))


def _shown(name: str, value) -> str:
    item = LAYOUT.item(name)
    unit = "" if item.unit in ("", "-") else f" {item.unit}"
    return f"{name} = {hparams.toml_value(value)}{unit}"


@xcp.command("a2l")
@tick_option
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write here instead of stdout.")
@click.pass_context
@user_errors
def a2l_command(ctx, tick_s, output):
    """Print the ECU's A2L (ASAP2 1.71): every parameter, measurement, the DAQ event and XCP on CAN."""
    o = ctx.obj
    text = a2l_text(LAYOUT, cmd_id=o["cmd_id"], res_id=o["res_id"], tick_s=tick_s,
                    bitrate=o["bus"][2] or 500_000)
    if output is None:
        sys.stdout.buffer.write(text.encode("latin-1"))
    elif not output.parent.is_dir():
        raise UserError(f"{output.parent}: no such directory")
    else:
        write_text(output, text)
        click.echo(f"wrote {output}", err=True)


@xcp.command("list")
@user_errors
def list_command():
    """Every parameter and measurement with its address, type, range and unit (no bus needed)."""
    for item in (*LAYOUT.characteristics, *LAYOUT.measurements):
        kind = "param" if isinstance(item, Characteristic) else "meas "
        lo, hi = item.limits()
        rng = "|".join(item.choices) if item.choices else f"[{lo:g}, {hi:g}]"
        click.echo(f"{kind} 0x{item.address:08X} {item.datatype:<12} {item.name:<40} {rng} {item.unit}".rstrip())


@xcp.command("read")
@click.argument("names", nargs=-1, required=True)
@click.option("--json", "as_json", is_flag=True, help="The values as a JSON object.")
@click.pass_context
@user_errors
def read_command(ctx, names, as_json):
    """Read parameters (the page XCP accesses) and measurements from the running ECU."""
    for n in names:
        LAYOUT.item(n)
    with _session(ctx) as s:
        values = s.read(list(names))
    click.echo(json.dumps(values) if as_json else "\n".join(_shown(n, v) for n, v in values.items()))


@xcp.command("write")
@click.argument("name")
@click.argument("value")
@click.pass_context
@user_errors
def write_command(ctx, name, value):
    """Write one parameter into the ECU's working page; it acts from the ECU's next tick."""
    LAYOUT.item(name)
    with _session(ctx) as s:
        was = s.read([name])[name]
        now = s.write(name, value)
    click.echo(f"{_shown(name, now)}  (was {hparams.toml_value(was)})")


@xcp.command("upload")
@click.argument("params_file", type=click.Path(dir_okay=False))
@click.pass_context
@user_errors
def upload_command(ctx, params_file):
    """Write a parameter set (a TOML file as --params takes) into the ECU's working page: only what differs."""
    params = load_params(params_file)
    with _session(ctx) as s:
        changes = s.upload(params)
    for name, was, now in changes:
        click.echo(f"{_shown(name, now)}  (was {hparams.toml_value(was)})")
    click.echo(f"{len(changes)} parameters written" if changes else "the ECU already runs this parameter set")


@xcp.command("download")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="The calibration file to write (refused if it exists, unless --force).")
@click.option("--force", is_flag=True, help="Overwrite an existing file.")
@click.pass_context
@user_errors
def download_command(ctx, output, force):
    """The running values (the page XCP accesses) into a calibration file that --params loads."""
    if output.exists() and not force:
        raise UserError(f"{output} exists; choose another -o or add --force")
    if not output.parent.is_dir():
        raise UserError(f"{output.parent}: no such directory")
    with _session(ctx) as s:
        params = s.params()
    write_text(output, hparams.to_toml(params))
    click.echo(f"wrote {output}")


@xcp.command("page")
@click.argument("page", type=click.Choice(tuple(PAGES)), required=False)
@click.option("--restore", is_flag=True, help="Copy the reference page onto the working page first "
                                              "(COPY_CAL_PAGE): back to the calibration the ECU started with.")
@click.pass_context
@user_errors
def page_command(ctx, page, restore):
    """Show the page the ECU runs on, or switch the ECU (and XCP) to the working or the reference page."""
    with _session(ctx) as s:
        if restore:
            s.restore()
        now = s.page(page)
    click.echo(f"the ECU runs on the {now} page" + (" (working page restored from the reference)" if restore else ""))


@xcp.command("measure")
@click.argument("names", nargs=-1, required=True)
@click.option("--duration", "duration_s", type=click.FloatRange(0.01, 86400.0), required=True,
              help="Seconds to measure (Ctrl-C stops earlier and keeps what was measured).")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="MF4 (.mf4, asammdf) or CSV (.csv) file.")
@click.option("--prescaler", type=click.IntRange(1, 255), default=1, show_default=True,
              help="Sample every N-th tick.")
@click.pass_context
@user_errors
def measure_command(ctx, names, duration_s, output, prescaler):
    """Measure parameters and variables synchronously: DAQ at the ECU's tick event."""
    from tqdm import tqdm

    measuring.check_output(output)
    for n in names:
        LAYOUT.item(n)
    with tqdm(total=duration_s, unit="s", bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s [{remaining}]",
              file=sys.stderr, disable=None) as bar:
        def progress(t_s: float) -> None:
            bar.n = t_s
            bar.refresh()
        times, rows, items, interrupted = measuring.measure(_session_kwargs(ctx), LAYOUT, list(names), duration_s,
                                                            prescaler, progress)
    measuring.write(output, times, rows, items)
    span = f", {times[-1] - times[0]:.2f} s of ECU time" if len(times) > 1 else ""
    done = f"wrote {output}: {len(times)} samples of {len(items)} values{span}"
    if interrupted is None:
        click.echo(done)
        return 0
    if interrupted == "Ctrl-C":
        click.echo(f"interrupted (Ctrl-C): {done}")
        return 130
    click.echo(f"error: {interrupted}; {done}", err=True)
    return 1
