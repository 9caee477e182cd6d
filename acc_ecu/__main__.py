"""`python -m acc_ecu`: the ACC ECU as a process on a CAN bus."""

from __future__ import annotations

from hilbase.lean import skip_asammdf

skip_asammdf()  # before anything imports python-can (hilbase.lean)

import click  # noqa: E402

from acc_ecu.node import EcuNode  # noqa: E402
from acc_ecu.params import load_params  # noqa: E402
from acc_ecu.runtime import run  # noqa: E402
from acc_ecu.tick import tick_option  # noqa: E402
from acc_ecu.xcp.port import XcpPort  # noqa: E402
from a2l.access import secret, xcp_options  # noqa: E402
from dbc import Network  # noqa: E402
from dbc.bus import open_bus, resolve  # noqa: E402
from embedded_bus.client import node_stats  # noqa: E402
from embedded_bus.stats import episodes_json  # noqa: E402
from hilbase.cli import bus_options, run_command, user_errors  # noqa: E402
from hilbase.errors import UserError  # noqa: E402
from hilbase.lifeline import watch_parent  # noqa: E402
from hilbase.usage import Usage, write_json  # noqa: E402

LATE_TICK_S = 0.005  # a tick starting this late is logged with its time (to line faults up with host stalls)


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@bus_options
@tick_option
@click.option("--params", "params_path", type=click.Path(dir_okay=False), default=None,
              help="TOML calibration file (tables mirror acc_ecu.params).")
@click.option("--controller", default=None, help="Upper controller (overrides the calibration).")
@click.option("--dbc", "dbc_path", type=click.Path(dir_okay=False), default=None, help="Network definition.")
@click.option("--duration", type=float, default=None, help="Stop after this many seconds (default: run until killed).")
@click.option("--stats-out", type=click.Path(dir_okay=False), default=None,
              help="Write tick timing, supervision and bus statistics as JSON here on exit.")
@click.option("--no-xcp", is_flag=True, help="No XCP slave (it answers on --xcp-cmd-id by default).")
@xcp_options
@user_errors
def main(interface, channel, bitrate, tick_s, params_path, controller, dbc_path, duration, stats_out, no_xcp,
         xcp_cmd_id, xcp_res_id, xcp_secret_file):
    """Run the ACC ECU: read sensor frames, run the stack every tick, send actuator and status frames."""
    watch_parent()
    usage = Usage()
    params = load_params(params_path, controller)
    network = Network.load(dbc_path)
    xcp_secret = None if no_xcp else secret(xcp_secret_file, who="ECU")
    if not no_xcp and any(network.name_of(i) for i in (xcp_cmd_id, xcp_res_id)):
        raise UserError(f"XCP ids 0x{xcp_cmd_id:X}/0x{xcp_res_id:X} clash with the DBC's frames; choose others")
    bus = open_bus(resolve(interface, channel, bitrate))
    node = EcuNode(network, params, tick_s, design_all_up_front=True)
    xcp = None if no_xcp else XcpPort(node, xcp_secret, xcp_cmd_id, xcp_res_id)
    try:
        stats = run(bus, node, duration, on_ready=lambda: print("ecu ready", flush=True), xcp=xcp)
    finally:
        bus.shutdown()
    summary = stats.summary()
    if stats_out:
        write_json(stats_out, {"tick": summary, "late_ticks": episodes_json(stats.late_episodes(LATE_TICK_S)),
                               "supervision": node.supervision_summary(), "bus": node_stats(bus),
                               "usage": usage.summary(), "error": stats.error,
                               "xcp": None if xcp is None else xcp.summary()})
    click.echo(f"ecu: {summary['ticks']} ticks, period {summary['period_mean_ms']:.3f} ms, "
               f"jitter p99 {summary['jitter_p99_ms']:.3f} ms, overruns {summary['overruns']}", err=True)
    if stats.error:
        click.echo(f"error: lost the bus: {stats.error}", err=True)
        return 1


if __name__ == "__main__":
    run_command(main)
