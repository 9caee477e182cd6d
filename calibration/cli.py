"""`acc-hil`: thin click commands; the work is done in calibration.run, dbc.bus and friends."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import click

from a2l.access import secret as xcp_secret
from a2l.access import xcp_options
from acc_ecu.params import load_params
from acc_ecu.tick import tick_option
from acc_ecu.upper import REGISTRY
from calibration import faults
from calibration import identify as throttle_id
from calibration import paramset
from calibration.compare import DEFAULT_SCENARIOS, NOISE_CHOICES, markdown, run_compare, write
from calibration.session.cli import calibrate
from calibration.monitor import monitor_command
from calibration.xcp.cli import xcp
from calibration.run import TRACE_FORMATS, RunRequest, default_out_dir, execute
from calibration.summary import human
from dbc import Network
from dbc.bus import resolve
from embedded_bus.__main__ import bus_server_options
from embedded_bus.__main__ import start as start_bus
from hilbase import params as hparams
from hilbase.cli import bus_options, run_command, user_errors
from hilbase.errors import UserError
from hilbase.usage import write_text
from vehicle_sim import scenario as scenarios
from vehicle_sim.vehicle import load_vehicle


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
def main():
    """ACC hardware-in-the-loop: an ECU and a vehicle simulator on a CAN bus."""


@main.command()
@click.option("--scenario", default="lead-sinusoidal-noisy", show_default=True,
              help="Built-in scenario name (see 'acc-hil scenarios') or a TOML path.")
@tick_option
@bus_options
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Output folder (default runs/<timestamp>-<scenario>/).")
@click.option("--json", "as_json", is_flag=True, help="Print summary.json instead of the human summary.")
@click.option("--sil", is_flag=True, help="Same code in one process, lockstep, as fast as possible.")
@click.option("--controller", default=None, help="Upper controller (default: the calibration's, lqr).")
@click.option("--params", "params_path", type=click.Path(dir_okay=False), default=None,
              help="ECU calibration TOML.")
@click.option("--vehicle", default=None, help="Built-in vehicle name or vehicle TOML path.")
@click.option("--no-noise", is_flag=True, help="Sensor noise off whatever the scenario says.")
@click.option("--trace-format", type=click.Choice(TRACE_FORMATS), default="blf", show_default=True,
              help="CAN trace format: Vector BLF, Vector ASC or candump log.")
@click.option("--dbc", "dbc_path", type=click.Path(dir_okay=False), default=None, help="Network definition.")
@xcp_options
@user_errors
def run(scenario, tick_s, interface, channel, bitrate, out_dir, as_json, sil, controller, params_path, vehicle,
        no_noise, trace_format, dbc_path, xcp_cmd_id, xcp_res_id, xcp_secret_file):
    """Run a closed-loop scenario: real time over a CAN bus by default, or --sil.

    Exit status: 0 clean; 1 a collision, an ECU fault or actuator fallback the scenario did not inject, or a
    run that could not complete (partial results kept); 2 bad input; 130/143 stopped by Ctrl-C/SIGTERM
    (partial results kept).
    """
    if sil and (interface or channel or bitrate):
        raise UserError("--sil runs in one process without a bus; drop -i/-c/-b, or drop --sil")
    if sil and xcp_secret_file:
        raise UserError("--sil has no ECU process to reach over XCP; drop --xcp-secret-file, or drop --sil")
    spec = resolve(interface, channel, bitrate)
    ecu_xcp = ("--xcp-cmd-id", hex(xcp_cmd_id), "--xcp-res-id", hex(xcp_res_id))
    if xcp_secret_file:
        xcp_secret(xcp_secret_file)   # readable and not empty, before anything starts
        ecu_xcp += ("--xcp-secret-file", str(Path(xcp_secret_file).resolve()))
    try:
        result = execute(RunRequest(scenario=scenario, tick_s=tick_s, bus=spec, out_dir=out_dir, sil=sil,
                                    controller=controller, params_path=params_path, vehicle=vehicle,
                                    no_noise=no_noise, trace_format=trace_format, dbc_path=dbc_path,
                                    ecu_xcp=ecu_xcp))
    except KeyboardInterrupt:
        raise SystemExit(130) from None
    s = result.summary
    click.echo(json.dumps(s, indent=2) if as_json else human(s) + f"\n  results in {s['out_dir']}")
    if result.message:
        click.echo(result.message, err=True)
    return result.exit_status


@main.command()
@click.option("--controllers", default=None,
              help="Comma-separated upper controllers (default: every one, in registry order).")
@click.option("--scenario", "scenario_names", multiple=True, default=DEFAULT_SCENARIOS, show_default=True,
              help="Scenario name or TOML path; repeat for several.")
@click.option("--noise", type=click.Choice(NOISE_CHOICES), default="both", show_default=True,
              help="Run each scenario with sensor noise on, off, or both (same seed).")
@click.option("--params", "params_path", type=click.Path(dir_okay=False), default=None,
              help="ECU calibration TOML shared by all controllers.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Output folder (default runs/<timestamp>-compare/).")
@click.option("--json", "as_json", is_flag=True, help="Print the table as JSON instead of markdown.")
@user_errors
def compare(controllers, scenario_names, noise, params_path, out_dir, as_json):
    """Run controllers side by side in SIL: a table and overlay plots like the report's Fig. 27/28."""
    names = [c.strip() for c in controllers.split(",") if c.strip()] if controllers else list(REGISTRY)
    rows, traces = run_compare(names, list(scenario_names), noise, load_params(params_path, None))
    out = out_dir or default_out_dir("compare")
    files = write(out, rows, traces)
    click.echo(json.dumps(rows, indent=2) if as_json else markdown(rows) + f"\nresults in {out}: "
               + ", ".join(f.name for f in files))


@main.command("faults")
@click.option("--scenario", "scenario_names", multiple=True, default=None,
              help="Scenario name or TOML path; repeat for several (default: the report's Table 3 scenarios).")
@click.option("--at", "at_s", type=click.FloatRange(0.0, 3600.0, min_open=True), default=faults.DEFAULT_AT_S,
              show_default=True, help="When every fault begins, in seconds into the scenario.")
@click.option("--case", "only", multiple=True,
              help="Only these cases: FRAME/KIND (VEHICLE_STATE/lost), a kind (lost), a frame, babble, "
                   "ecu-silent, sensors-silent; repeatable.")
@click.option("--seed", type=click.IntRange(0, 2**32 - 1), default=None,
              help="Sensor-noise seed for every scenario (default: each scenario's own).")
@click.option("--workers", type=click.IntRange(0, 256), default=0, show_default=True,
              help="Processes to run cases in; 0 = one per CPU.")
@tick_option
@click.option("--params", "params_path", type=click.Path(dir_okay=False), default=None, help="ECU calibration TOML.")
@click.option("--vehicle", default=None, help="Built-in vehicle name or vehicle TOML path.")
@click.option("--dbc", "dbc_path", type=click.Path(dir_okay=False), default=None, help="Network definition.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Report folder (default runs/<timestamp>-faults/): faults.json, faults.md, faults.html.")
@click.option("--json", "as_json", is_flag=True, help="Print the cases as JSON instead of the table.")
@user_errors
def faults_command(scenario_names, at_s, only, seed, workers, tick_s, params_path, vehicle, dbc_path, out_dir,
                   as_json):
    """Fault-injection campaign in SIL: every fault kind on every frame id, judged on detection and on
    ground truth. Exit status 1 if any case is unsafe, undetected, a false alarm or slow to recover."""
    from tqdm import tqdm
    names = tuple(scenario_names) or tuple(scenarios.table3_names())
    c = faults.Campaign(scenarios=names, params=load_params(params_path, None), vehicle=load_vehicle(vehicle),
                        tick_s=tick_s, at_s=at_s, seed=seed, workers=workers, dbc_path=dbc_path, only=tuple(only))
    jobs = faults.plan(c, Network.load(dbc_path))  # checks every input before anything runs
    total = len(jobs)
    out = out_dir or default_out_dir("faults")
    t0 = time.monotonic()
    with tqdm(total=total, unit="case", desc="fault campaign", file=sys.stderr, disable=None) as bar:
        records, complete = faults.run_campaign(c, jobs, progress=lambda n, _total: bar.update(n - bar.n))
    meta = faults.campaign_meta(c, records, complete, time.monotonic() - t0)
    files = faults.write(out, records, meta)
    click.echo(faults.table_json(records, meta) if as_json else faults.markdown(records))
    bad = faults.failures(records)
    click.echo(f"{meta['cases']} cases over {len(names)} scenario(s) in {meta['wall_s']:.0f} s: {meta['passed']} pass, "
               f"{len(bad)} not; report in {', '.join(str(f) for f in files)}", err=True)
    if not complete:
        click.echo(f"interrupted after {len(records)} of {total} cases; partial report in {out}", err=True)
        return 130
    return 1 if bad else 0


@main.command()
@bus_server_options
@user_errors
def bus(host, port, bitrate, queue_depth, stats_out):
    """Start the embedded CAN bus alone; prints the channel to pass with -i embedded -c."""
    start_bus(host, port, bitrate, queue_depth, stats_out)


@main.group(invoke_without_command=True)
@click.option("--params", "params_path", type=click.Path(dir_okay=False), default=None,
              help="Show this calibration file over the defaults.")
@click.pass_context
@user_errors
def params(ctx, params_path):
    """Print the ECU calibration as TOML: every parameter with unit, range and meaning; or diff and merge sets."""
    if ctx.invoked_subcommand is None:
        click.echo(hparams.to_toml(load_params(params_path, None)), nl=False)
    elif params_path is not None:
        raise UserError(f"--params goes with 'acc-hil params' alone; 'params {ctx.invoked_subcommand}' takes files")


@params.command("diff")
@click.argument("a", type=click.Path(dir_okay=False))
@click.argument("b", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="The differences as JSON.")
@user_errors
def params_diff(a, b, as_json):
    """What differs between two calibration files (each over the defaults), with units and declared ranges.
    Exit status 0 whether or not they differ."""
    rows = paramset.diff(load_params(a), load_params(b))
    click.echo(json.dumps(rows, indent=2) if as_json else paramset.diff_text(rows, a, b), nl=as_json)


@params.command("merge")
@click.argument("base", type=click.Path(dir_okay=False))
@click.argument("overlay", type=click.Path(dir_okay=False))
@click.option("-o", "--output", "output", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="The merged, complete parameter set (a new file; refused if it exists).")
@user_errors
def params_merge(base, overlay, output):
    """BASE with OVERLAY's values over it (e.g. a session's calibrated.toml over the set it tuned), checked
    whole, written as a complete calibration file."""
    if output.exists():
        raise UserError(f"{output} exists; choose another -o")
    merged = paramset.merge_files(base, overlay)
    if not output.parent.is_dir():
        raise UserError(f"{output.parent}: no such directory")
    write_text(output, hparams.to_toml(merged))
    click.echo(f"wrote {output}")


@main.command("scenarios")
@user_errors
def list_scenarios():
    """List the built-in scenarios, one line each."""
    names = scenarios.builtin_names()
    width = max(map(len, names))
    for name in names:
        click.echo(f"{name:<{width}}  {scenarios.load(name).description}")


@main.command("identify")
@click.option("--speed-kph", type=click.FloatRange(*throttle_id.SPEED_RANGE_KPH), default=throttle_id.DEFAULT_SPEED_KPH,
              show_default=True, help="Operating speed (10-180 km/h), straight flat road.")
@click.option("--relay-pct", type=click.FloatRange(0.0, throttle_id.RELAY_MAX_PCT, min_open=True), default=None,
              help="Relay amplitude d, throttle % either side of the throttle holding the speed (0-50; default: "
                   "90 % of the room that throttle leaves to closed or full throttle, at most 10 %).")
@click.option("--vehicle", default=None, help="Built-in vehicle name or vehicle TOML path.")
@tick_option
@click.option("--duration-s", type=click.FloatRange(*throttle_id.DURATION_RANGE_S),
              default=throttle_id.DEFAULT_DURATION_S, show_default=True,
              help="Experiment length, the 5 s settle phase and 2 s transient included.")
@click.option("--params", "params_path", type=click.Path(dir_okay=False), default=None,
              help="ECU calibration TOML: its accel_filter_s, throttle map and Ziegler-Nichols factors.")
@click.option("--no-noise", is_flag=True, help="Sensor noise off (default: on, fixed seed, as the ECU sees it).")
@click.option("--write", "write_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write the [throttle] table to this new file, or with --force set the two values in an "
                   "existing calibration file, keeping the rest of it.")
@click.option("--force", is_flag=True, help="With --write: update an existing file.")
@user_errors
def identify_command(speed_kph, relay_pct, vehicle, tick_s, duration_s, params_path, no_noise, write_path, force):
    """Measure the throttle loop's ultimate gain K_u and period T_u by relay feedback in SIL."""
    if force and write_path is None:
        raise UserError("--force goes with --write")
    params = load_params(params_path, None)
    car = load_vehicle(vehicle)
    if write_path is not None:
        throttle_id.check_write_target(write_path, force)
    ident = throttle_id.identify(car, params, speed_kph, relay_pct, tick_s, duration_s, not no_noise)
    click.echo(throttle_id.report(ident, params.throttle), nl=False)
    if write_path is not None:
        throttle_id.write_table(write_path, ident, force)
        click.echo(f"wrote {write_path}")


main.add_command(calibrate)
main.add_command(xcp)
main.add_command(monitor_command, "monitor")


def entry() -> None:
    """The ``acc-hil`` console script."""
    run_command(main)
