"""`python -m embedded_bus` (and `acc-hil bus`): run the embedded CAN bus server."""

from __future__ import annotations

from hilbase.lean import skip_asammdf

skip_asammdf()  # before anything imports python-can (hilbase.lean)

import click  # noqa: E402

from embedded_bus.model import DEFAULT_BITRATE, DEFAULT_QUEUE_DEPTH  # noqa: E402
from hilbase.cli import run_command, user_errors  # noqa: E402
from hilbase.errors import UserError  # noqa: E402
from hilbase.lifeline import watch_parent  # noqa: E402


def bus_server_options(f):
    f = click.option("--stats-out", type=click.Path(dir_okay=False), default=None,
                     help="Write bus load, drops, queueing delay and gaps per id as JSON here on exit.")(f)
    f = click.option("--queue-depth", type=click.IntRange(1, 100_000), default=DEFAULT_QUEUE_DEPTH,
                     show_default=True, help="Frames a node may have waiting for the bus; more are dropped.")(f)
    f = click.option("-b", "--bitrate", type=click.IntRange(10_000, 1_000_000), default=DEFAULT_BITRATE,
                     show_default=True, help="Bit rate in bit/s: what the bus can carry per second.")(f)
    f = click.option("--port", type=click.IntRange(0, 65535), default=0, show_default=True,
                     help="TCP port; 0 = a free one.")(f)
    f = click.option("--host", default="127.0.0.1", show_default=True,
                     help="Address to bind (loopback unless you mean it).")(f)
    return f


def start(host: str, port: int, bitrate: int, queue_depth: int, stats_out: str | None) -> None:
    """Serve until SIGTERM/SIGINT (or the death of a parent that started us with a lifeline)."""
    from embedded_bus.server import EmbeddedServer, serve
    watch_parent()
    try:
        server = EmbeddedServer(host, port, bitrate, queue_depth)
    except OSError as e:
        raise UserError(f"cannot start the embedded bus on {host}:{port}: {e.strerror or e}") from None
    try:
        serve(server, stats_out)
    except OSError as e:
        raise UserError(f"the embedded bus on {server.channel} stopped: {e.strerror or e}") from None


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@bus_server_options
@user_errors
def main(host, port, bitrate, queue_depth, stats_out):
    """Run the embedded CAN bus; prints the channel to pass with -i embedded -c."""
    start(host, port, bitrate, queue_depth, stats_out)


if __name__ == "__main__":
    run_command(main)
