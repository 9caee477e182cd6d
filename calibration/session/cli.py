"""``acc-hil calibrate TARGET``: one click command per target over the options every session shares."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from acc_ecu.tick import tick_option
from calibration.executor import executor
from calibration.run import default_out_dir, scenario_arg
from calibration.session import experiments, runner
from calibration.session.targets import TARGETS, Settings
from hilbase import params as hparams
from hilbase.cli import user_errors
from hilbase.errors import UserError

EXIT_FAILED, EXIT_INTERRUPTED = 1, 130


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
def calibrate():
    """Tune a group of ECU parameters in SIL against an objective; writes a session folder with
    calibrated.toml (load it with --params), session.json, report.html and PNG figures.

    Exit status: 0 done; 1 done but the calibrated set collides in a before/after run; 2 bad input;
    130 interrupted (the best so far is written; continue with --resume DIR).
    """


def session_options(default_budget: int, default_scenarios: tuple[str, ...], default_validation: tuple[str, ...],
                    scenarios: bool = True):
    def wrap(f):
        opts = [
            click.option("--validation", "validation", multiple=True, default=default_validation, show_default=True,
                         help="Held-out scenario (name or TOML path) for the before/after report; repeatable."),
            click.option("--params", "params_path", type=click.Path(dir_okay=False), default=None,
                         help="Base calibration TOML (default: the built-in defaults)."),
            click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
                         help="Session folder (default runs/<timestamp>-calibrate-<target>/)."),
            click.option("--seed", type=int, default=1, show_default=True, help="Optimiser seed."),
            click.option("--workers", type=click.IntRange(0, 256), default=0, show_default=True,
                         help="Processes evaluating candidates; 0 = one per CPU. The result does not depend on it."),
            click.option("--budget", type=int, default=default_budget, show_default=True,
                         help="Evaluations the optimiser may make (the base is evaluated once more, as 'before')."),
            click.option("--resume", "resume_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
                         help="Continue the interrupted session in DIR (its own settings are used)."),
            click.option("--json", "as_json", is_flag=True, help="Print the result as JSON on stdout."),
            click.option("--vehicle", default="", help="Built-in vehicle name or vehicle TOML path."),
            click.option("--bounds", multiple=True, help="KEY=LO:HI search bounds for a knob, inside its declared "
                                                         "range; repeatable."),
            tick_option,
        ]
        if scenarios:
            opts.insert(0, click.option("--scenario", "scenarios", multiple=True, default=default_scenarios,
                                        show_default=True,
                                        help="Tuning scenario (name or TOML path); repeatable."))
        for o in reversed(opts):
            f = o(f)
        return f
    return wrap


OPTION_OF = {"speeds_kph": "speed-kph", "scenarios": "scenario", "box_factor": "box", "tick_s": "tick-ms"}


def _settings(target: str, **values) -> Settings:
    """Settings through the same schema as every file, so an out-of-range option is one clear line naming
    the option as typed."""
    data = Settings(target=target).mapping() | {k: list(v) if isinstance(v, tuple) else v for k, v in values.items()
                                                   if v != ()}
    try:
        return hparams.from_mapping(Settings, data)
    except UserError as e:
        msg = str(e)
        for name in Settings.__dataclass_fields__:
            msg = msg.replace(f"'{name}", f"'--{OPTION_OF.get(name, name.replace('_', '-'))}")
        raise UserError(msg) from None


def _run(ctx: click.Context, target: str, params_path, out_dir, workers, resume_dir, as_json, **values) -> int:
    from tqdm import tqdm
    if resume_dir is not None:
        given = [p.name for p in ctx.command.params if p.name not in ("resume_dir", "workers", "as_json")
                 and ctx.get_parameter_source(p.name) is click.core.ParameterSource.COMMANDLINE]
        if given:
            raise UserError(f"--resume takes the session's own settings; drop --{given[0].replace('_', '-')}")
        s = runner.resume_session(resume_dir)
        if s.target.name != target:
            raise UserError(f"{resume_dir} is a '{s.target.name}' session; resume it with "
                            f"'acc-hil calibrate {s.target.name} --resume {resume_dir}'")
    else:
        if values.get("budget", 1) < 1:
            raise UserError(f"--budget {values['budget']}: a session needs at least one evaluation")
        for key in ("scenarios", "validation"):  # a file by its absolute path, so --resume works from anywhere
            values[key] = tuple(scenario_arg(n) if Path(n).is_file() else n for n in values.get(key, ()))
        settings = _settings(target, **values)
        try:
            s = runner.new_session(settings, params_path, out_dir or default_out_dir(f"calibrate-{target}"))
        except KeyboardInterrupt:
            click.echo("interrupted while identifying K_u and T_u; nothing written", err=True)
            return EXIT_INTERRUPTED
    bar = tqdm(total=s.settings.budget, unit="eval", desc=f"calibrate {target}", file=sys.stderr, disable=None,
               bar_format="{l_bar}{bar}| {n:.1f}/{total} [{elapsed}<{remaining}{postfix}]")
    progress = runner.Progress(advance=bar.update, best=lambda f: bar.set_postfix_str(f"best {f:.4g}"),
                               phase=lambda name: bar.set_description(f"{target}: {name}"))
    try:
        with executor(workers, experiments.init_worker, (None,)) as pool:
            outcome = runner.run(s, pool, progress)
    finally:
        bar.close()
    summary = outcome.summary
    click.echo(json.dumps(summary, indent=2) if as_json else _human(summary))
    if not outcome.complete:
        kept = "best so far" if "fitness_after" in summary else "nothing evaluated yet; session.json"
        click.echo(f"interrupted after {summary['evaluations']} of {summary['budget']} evaluations; {kept} in "
                   f"{s.out}; continue with: acc-hil calibrate {target} --resume {s.out}", err=True)
        return EXIT_INTERRUPTED
    if summary.get("after_collisions"):
        click.echo(f"the calibrated set collides in {summary['after_collisions']} before/after run(s); see "
                   f"{s.out / 'report.html'}", err=True)
        return EXIT_FAILED
    return 0


def _human(summary: dict) -> str:
    lines = [f"calibrate {summary['target']}: {summary['evaluations']} evaluations"
             + ("" if summary["complete"] else " (interrupted)")]
    if "fitness_before" in summary:
        lines.append(f"  fitness {summary['fitness_before']:.5g} -> {summary['fitness_after']:.5g} "
                     f"(evaluation {summary['best_evaluation']})")
        for c in summary["changed"]:
            lines.append(f"  {c['key']}: {c['a']!r} -> {c['b']!r} {c['unit']}".rstrip())
    lines.append(f"  session folder {summary['out_dir']}: " + ", ".join(Path(f).name for f in summary["files"]))
    return "\n".join(lines)


def _command(name: str, extra: list, scenarios: bool = True):
    t = TARGETS[name]

    def cmd(**kwargs):
        ctx = click.get_current_context()
        return _run(ctx, name, **kwargs)
    cmd.__doc__ = t.summary[0].upper() + t.summary[1:] + "."
    f = session_options(t.default_budget, t.default_scenarios, t.default_validation, scenarios)(cmd)
    for o in reversed(extra):
        f = o(f)
    calibrate.command(name)(user_errors(f))


_WEIGHT = click.option("--weight", type=float, default=0.5, show_default=True,
                       help="Pick on the trade-off: weight of the first cost (0-1); 0.5 is the knee.")
_OBJ = [click.option("--w-d-err", type=float, default=1.0, show_default=True, help="Weight on ms(d_err), 1/m^2."),
        click.option("--w-v-rel", type=float, default=1.0, show_default=True, help="Weight on ms(v_rel), s^2/m^2."),
        click.option("--w-accel", type=float, default=1.0, show_default=True, help="Weight on ms(a), s^4/m^2."),
        click.option("--w-jerk", type=float, default=0.0, show_default=True,
                     help="Weight on ms(jerk), s^6/m^2 (0: the report's cost, which has no jerk term)."),
        click.option("--box", "box_factor", type=float, default=10.0, show_default=True,
                     help="Search each lqr weight within [1/box, box] times its base value.")]

_command("fuzzy-pid", [
    click.option("--speed-kph", "speeds_kph", multiple=True, type=float, default=(30.0, 60.0, 90.0), show_default=True,
                 help="Step experiment speed; repeatable."),
    click.option("--step-mps2", type=float, default=0.5, show_default=True, help="Acceleration step."),
    click.option("--w-rise", type=float, default=1.0, show_default=True, help="Fitness weight on rise time, 1/s."),
    click.option("--w-overshoot", type=float, default=2.0, show_default=True,
                 help="Fitness weight on overshoot (fraction of the step)."),
    click.option("--w-iae", type=float, default=1.0, show_default=True, help="Fitness weight on IAE, s/m."),
    click.option("--zn", is_flag=True, help="Also tune the Ziegler-Nichols factors."),
    click.option("--no-identify", "identify", is_flag=True, flag_value=False, default=True,
                 help="Keep the base's K_u, T_u instead of identifying them first."),
    click.option("--no-noise", "noise", is_flag=True, flag_value=False, default=True,
                 help="Step experiments without sensor noise."),
    click.option("--particles", type=int, default=10, show_default=True, help="Swarm size."),
], scenarios=False)
_command("buffer-zone", [_WEIGHT])
_command("t-safety", [_WEIGHT])
_command("lqr", _OBJ)
_command("alqg", _OBJ + [click.option("--lqr-budget", type=int, default=20, show_default=True,
                                      help="Evaluations of phase 1, the lqr descent (part of --budget).")])
