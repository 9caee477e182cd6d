"""`python -m vehicle_sim`: the vehicle, its traffic and its sensors as a process on a CAN bus."""

from __future__ import annotations

from hilbase.lean import skip_asammdf

skip_asammdf()  # before anything imports python-can (hilbase.lean)

import time  # noqa: E402

import click  # noqa: E402

from dbc import Network  # noqa: E402
from dbc.bus import open_bus, resolve  # noqa: E402
from embedded_bus.client import node_stats  # noqa: E402
from hilbase.cli import bus_options, run_command, user_errors  # noqa: E402
from hilbase.lifeline import watch_parent  # noqa: E402
from hilbase.ticker import StopFlag  # noqa: E402
from hilbase.usage import Usage, write_json  # noqa: E402
from vehicle_sim import scenario as scenarios  # noqa: E402
from vehicle_sim import truth  # noqa: E402
from vehicle_sim.node import SimNode  # noqa: E402
from vehicle_sim.runtime import run  # noqa: E402
from vehicle_sim.vehicle import load_vehicle  # noqa: E402


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@bus_options
@click.option("--scenario", "scenario_name", default="lead-sinusoidal-noisy", show_default=True,
              help="Built-in scenario name or a TOML path.")
@click.option("--vehicle", default=None, help="Built-in vehicle name or a vehicle TOML path.")
@click.option("--no-noise", is_flag=True, help="Switch sensor noise off whatever the scenario says.")
@click.option("--dbc", "dbc_path", type=click.Path(dir_okay=False), default=None, help="Network definition.")
@click.option("--truth-out", type=click.Path(dir_okay=False), default=None,
              help="Write the ground truth (.npz) here at the end (also when stopped early).")
@click.option("--stats-out", type=click.Path(dir_okay=False), default=None,
              help="Write the loop's timing, the actuators' supervision and bus statistics as JSON here on exit.")
@user_errors
def main(interface, channel, bitrate, scenario_name, vehicle, no_noise, dbc_path, truth_out, stats_out):
    """Simulate the vehicle and its traffic in real time, closing the loop with an ECU over CAN."""
    watch_parent()
    usage = Usage()
    sc = scenarios.load(scenario_name)
    if no_noise:
        sc = sc.without_noise()
    veh = load_vehicle(vehicle or sc.vehicle)
    network = Network.load(dbc_path)
    node = SimNode(network, sc, veh)
    bus = open_bus(resolve(interface, channel, bitrate))
    flag = StopFlag()
    t0 = time.monotonic()
    try:
        stats = run(bus, node, lambda: flag.stop)
    finally:
        bus.shutdown()
        if truth_out:  # whatever happened, the truth up to here is what explains it
            truth.save(truth_out, *node.truth())
    if stats_out:
        write_json(stats_out, {"loop": stats.summary(time.monotonic() - t0), "t_end_s": node.t_s,
                               "finished": node.finished, "supervision": node.supervision_summary(),
                               "bus": node_stats(bus), "usage": usage.summary()})
    click.echo(f"sim: {sc.name} to t={node.t_s:.2f} s, {stats.wakes} wakes, "
               f"{len(stats.late)} late by more than 5 ms", err=True)
    if stats.error:
        click.echo(f"error: lost the bus at t = {node.t_s:.2f} s: {stats.error}", err=True)
        return 1


if __name__ == "__main__":
    run_command(main)
