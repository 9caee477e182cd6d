"""Click pieces every process's command line shares: python-can bus options, user-error exits."""

from __future__ import annotations

import functools
import sys

import click

from hilbase.errors import UserError


def bus_options(f):
    """-i/--interface, -c/--channel, -b/--bitrate, as python-can's own tools spell them."""
    f = click.option("-b", "--bitrate", type=int, default=None, help="Bitrate in bit/s (interface dependent).")(f)
    f = click.option("-c", "--channel", default=None,
                     help="python-can channel, e.g. vcan0, or 127.0.0.1:PORT of a running embedded bus.")(f)
    f = click.option("-i", "--interface", default=None,
                     help="python-can interface (embedded, socketcan, virtual, ...). Default: python-can's config "
                          "(CAN_INTERFACE, ~/.canrc), else the embedded bus, started for the run.")(f)
    return f


def user_errors(f):
    """Print a UserError as one line on stderr and exit 2 (1 for :class:`~hilbase.errors.Lost`), without a
    traceback."""
    @functools.wraps(f)
    def wrapper(*args, **kwargs):
        try:
            return f(*args, **kwargs)
        except UserError as e:
            click.echo(f"error: {e}", err=True)
            sys.exit(getattr(e, "exit_status", 2))
    return wrapper


def run_command(cmd: click.Command, args: list[str] | None = None) -> None:
    """Run a click command as a program; a usage error is one ``error:`` line and exit 2.

    Click's own handling prints three lines (usage, hint, error); a calibration
    engineer scripting runs wants the one that says what is wrong.
    """
    try:
        rv = cmd.main(args, standalone_mode=False)
    except click.UsageError as e:
        hint = f" (see '{e.ctx.command_path} --help')" if e.ctx is not None else ""
        click.echo(f"error: {e.format_message()}{hint}", err=True)
        sys.exit(2)
    except click.Abort:
        sys.exit(130)
    sys.exit(rv if isinstance(rv, int) else 0)
