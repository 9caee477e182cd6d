"""Running a session: the base evaluated as "before", the optimiser's batches through the pool within the
budget, Ctrl-C, resume, the before/after runs on tuning and held-out scenarios, the session folder.

Determinism: a candidate's evaluation depends only on its parameter set (SIL runs on a fixed
epoch, its sensor noise is seeded by the scenario), the optimisers are seeded, and results are
reduced in submission order, so the session is the same for any pool and any number of workers.
Resume: session.json holds every evaluation; a resumed session runs the optimiser again from
the start and takes each candidate it has already evaluated from there instead of from SIL, so
it proposes the same candidates, reaches the same state, and continues where the interrupted one
stopped. It refuses to resume when a scenario file has changed since, and records the code
revision of every resumption.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import hashlib
import json
import subprocess
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from acc_ecu.params import EcuParams, load_params
from calibration import identify as throttle_id
from calibration import paramset
from calibration.executor import run_all
from calibration.session import experiments
from calibration.session.budget import budgeted
from calibration.session.experiments import Job
from calibration.session.space import Knob
from calibration.session.targets import (LQR_KEYS, Settings, Target, optimiser_settings, step_specs, sweep_pick,
                                         target, validation_steps)
from hilbase import params as hparams
from hilbase.errors import UserError
from hilbase.usage import write_json, write_text
from vehicle_sim import scenario as scenarios
from vehicle_sim.vehicle import load_vehicle

FORMAT = 1
SESSION_FILE = "session.json"


@dataclass
class Session:
    """A session's inputs, and what it has evaluated so far."""

    settings: Settings
    target: Target
    user_base: EcuParams  # --params as given: "before", and what calibrated.toml is the difference from
    base: EcuParams       # the search's start (after identification, with the target's controller)
    knobs: list[Knob]
    out: Path
    identification: dict | None = None
    revision: str | None = None     # the code's, when the session started
    started: str = field(default_factory=lambda: time.strftime("%Y-%m-%d %H:%M:%S"))
    resumed: list[dict] = field(default_factory=list)
    records: list[dict] = field(default_factory=list)
    cache: dict[str, dict] = field(default_factory=dict)  # parameter set -> its fitness and results
    traces: dict[str, list[dict]] = field(default_factory=dict)  # parameter set -> its runs' traces (this process)

    @property
    def before(self) -> EcuParams:
        c = self.target.controller
        return self.user_base if c is None else dataclasses.replace(self.user_base, controller=c)

    @property
    def start_values(self) -> dict[str, Any]:
        """The knobs' values in the start set, exactly (not rounded as proposals are)."""
        return {k.key: _start_value(self.base, k) for k in self.knobs}

    @property
    def start_unit(self) -> list[float]:
        return [k.unit(v) for k, v in zip(self.knobs, self.start_values.values())]


@dataclass(frozen=True, kw_only=True)
class Outcome:
    complete: bool
    summary: dict


class Progress:
    """What the runner reports as it goes (the CLI puts it on a tqdm bar)."""

    def __init__(self, advance: Callable[[float], None] = lambda n: None,
                 best: Callable[[float], None] = lambda f: None, phase: Callable[[str], None] = lambda p: None):
        self.advance, self.best, self.phase = advance, best, phase


def git_revision() -> str | None:
    """The checkout's commit (with '+' if it has changes), or None outside a git work tree."""
    root = Path(__file__).resolve().parents[2]
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    if rev.returncode != 0:
        return None
    return rev.stdout.strip() + ("+" if dirty.stdout.strip() else "")


def check_out_dir(out: Path) -> None:
    """Refuse a folder that cannot be written, or that holds another session (that is --resume's)."""
    if (out / SESSION_FILE).exists():
        raise UserError(f"{out} already holds a session; continue it with --resume {out}, or choose another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise UserError(f"cannot write the session folder {out}: {e.strerror or e}") from None


def new_session(settings: Settings, params_path: str | None, out: Path) -> Session:
    """Check every input before anything runs, identify K_u/T_u if asked, and open the folder."""
    tg = target(settings.target)
    user_base = load_params(params_path)
    _check_inputs(settings, tg)
    base = tg.prepare(user_base)
    ident = None
    if tg.uses_steps and settings.identify:
        vehicle = load_vehicle(settings.vehicle or None)
        ident_r = throttle_id.identify(vehicle, base, tick_s=settings.tick_s)
        values = throttle_id.throttle_values(ident_r)
        base = paramset.apply(base, {f"throttle.{k}": v for k, v in values.items()})
        ident = {"speed_kph": ident_r.speed_kph, **values, "cycles": ident_r.cycles,
                 "amplitude_mps2": ident_r.amplitude_mps2}
    s = Session(settings, tg, user_base, base, tg.knobs(settings, base), out, ident, git_revision())
    if _candidate(s, s.start_unit)[1] is None:
        raise UserError(f"the search's start ({_fmt_values(s.start_values)}) breaks the target's constraints "
                        f"(for lqr/alqg: the sum constraint, eq. 32); widen --bounds to include the base's values")
    check_out_dir(out)
    return s


def _fmt_values(values: dict) -> str:
    return ", ".join(f"{k} = {v}" for k, v in values.items())


def _check_inputs(s: Settings, tg: Target) -> None:
    if tg.uses_steps:
        if not s.speeds_kph:
            raise UserError("no step experiments: give at least one --speed-kph")
    elif not s.scenarios:
        raise UserError("empty scenario set: give at least one --scenario")
    for name in s.scenarios + s.validation:
        scenarios.load(name)
    load_vehicle(s.vehicle or None)
    if tg.name == "alqg" and s.lqr_budget > s.budget:
        raise UserError(f"--lqr-budget {s.lqr_budget} is above --budget {s.budget}; phase 1 is part of the budget")


def _fingerprints(s: Settings) -> dict[str, str]:
    """sha256 of every scenario file the session reads: a resumed session must see the same ones."""
    return {n: hashlib.sha256(scenarios.path_of(n).read_bytes()).hexdigest() for n in s.scenarios + s.validation}


def resume_session(folder: Path) -> Session:
    """The session recorded in ``folder``, with its evaluations as the cache."""
    path = folder / SESSION_FILE
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise UserError(f"--resume {folder}: no {SESSION_FILE} there; is it a session folder?") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise UserError(f"{path}: not a readable session file ({e})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise UserError(f"{path}: not a session file of format {FORMAT}")
    try:
        settings = hparams.from_mapping(Settings, doc["settings"], "settings.")
        user_base = hparams.from_mapping(EcuParams, tomllib.loads(doc["base_params_toml"]))
        base = hparams.from_mapping(EcuParams, tomllib.loads(doc["start_params_toml"]))
        tg = target(settings.target)
        s = Session(settings, tg, user_base, base, tg.knobs(settings, base), folder, doc.get("identification"),
                    doc.get("git_revision"), doc.get("started", ""), doc.get("resumed", []))
        changed = [n for n, h in _fingerprints(settings).items() if doc["scenario_sha256"].get(n) != h]
        if changed:
            raise UserError(f"scenario '{changed[0]}' has changed since the session started; a resumed session "
                            f"would not reach the same result, so start a new one")
        for r in doc["evaluations"]:
            params = s.before if r["phase"] == "base" else _candidate(s, None, r["values"])[1]
            if params is not None:
                s.cache[_key(params)] = {"fitness": r["fitness"], "results": r["results"]}
    except (KeyError, TypeError, AttributeError, tomllib.TOMLDecodeError) as e:
        raise UserError(f"{path}: damaged session file ({e!r})") from None
    except UserError as e:
        raise UserError(f"{path}: {e}") from None
    s.resumed.append({"at": time.strftime("%Y-%m-%d %H:%M:%S"), "git_revision": git_revision()})
    return s


def _key(params: EcuParams) -> str:
    """A candidate's identity: its whole parameter set (so the base and a search point equal to it are one)."""
    return hparams.to_toml(params)


def _jobs(s: Session, params: EcuParams, held_out: bool = False) -> list[Job]:
    """The tuning experiments of a candidate, or with ``held_out`` the validation ones; traced for the
    overlays (a trace is kept in memory only, never in session.json)."""
    st, tg = s.settings, s.target
    vehicle = load_vehicle(st.vehicle or None)
    if held_out:
        steps, names = validation_steps(st) if tg.uses_steps else (), st.validation
    else:
        steps, names = step_specs(st) if tg.uses_steps else (), st.scenarios
    return ([Job(params=params, vehicle=vehicle, tick_s=st.tick_s, step=sp, trace=True) for sp in steps]
            + [Job(params=params, vehicle=vehicle, tick_s=st.tick_s, scenario=scenarios.load(n), trace=True)
               for n in names])


def _evaluate(s: Session, pool: concurrent.futures.Executor, cands: list[tuple[dict, EcuParams]], phase: str,
              progress: Progress) -> tuple[list[dict | None], bool]:
    """Records for (values, params) candidates, aligned with them: None for one the ECU refused to build (not
    recorded, costs nothing); a parameter set already evaluated is taken from the cache, and one that
    appears twice in the batch runs once. After Ctrl-C: the leading candidates whose every job finished,
    and False."""
    todo = list(dict.fromkeys(_key(p) for _v, p in cands if _key(p) not in s.cache))
    params_of = {_key(p): p for _v, p in cands}
    jobs, owner = [], []
    for key in todo:
        js = _jobs(s, params_of[key])
        jobs += js
        owner += [key] * len(js)
    per = len(jobs) / len(todo) if todo else 1.0
    counted = phase != "base"
    results, ok = run_all(pool, experiments.run, jobs, (lambda n: progress.advance(1.0 / per)) if counted else None)
    for key in todo:
        mine = [j for j, o in enumerate(owner) if o == key]
        if all(j in results for j in mine):
            res = [results[j] for j in mine]
            refused = next((r["refused"] for r in res if "refused" in r), None)
            if refused is not None:
                s.cache[key] = {"refused": refused}
                continue
            s.traces[key] = [r.pop("trace") for r in res]
            s.cache[key] = {"fitness": s.target.fitness(s.settings, res), "results": res}
    out: list[dict | None] = []
    for values, params in cands:
        r = s.cache.get(_key(params))
        if r is None:
            break  # interrupted before this candidate finished
        if counted and _key(params) not in todo:
            progress.advance(1.0)
        if "refused" in r:
            out.append(None)
            continue
        s.records.append({"n": len(s.records), "phase": phase, "values": values, **r})
        out.append(s.records[-1])
        progress.best(min(x["fitness"] for x in s.records))
    return out, ok


def run(s: Session, pool: concurrent.futures.Executor, progress: Progress = Progress()) -> Outcome:
    """The whole session on ``pool`` (an executor whose workers ran :func:`experiments.init_worker`).

    On Ctrl-C it stops where it is, keeps the best so far and writes the folder all the same.
    """
    best, validation, complete = None, {}, False
    try:
        progress.phase("search")
        recs, ok = _evaluate(s, pool, [({"base": True}, s.before)], "base", progress)
        if recs == [None]:
            raise UserError(f"the base parameter set does not build: {s.cache[_key(s.before)]['refused']}")
        _save(s)
        if ok and recs and _search(s, pool, progress):
            best = _best(s)
            progress.phase("before/after runs")
            validation, complete = _validate(s, pool, best)
    except KeyboardInterrupt:
        complete = False
    return _finish(s, best if best is not None else _best(s), validation, complete)


def _candidate(s: Session, unit: list[float] | None, values: dict | None = None) -> tuple[dict, EcuParams | None]:
    """Knob values at a unit point (rounded to 4 digits, so what is written is what was evaluated; the start
    point exactly the start set's), or the given values, and the parameter set they make, None if the
    declared ranges or the target's constraints refuse it."""
    if values is None:
        values = s.start_values if unit == s.start_unit else {k.key: k.value(u) for k, u in zip(s.knobs, unit)}
    try:
        params = paramset.apply(s.base, values)
    except UserError:
        return values, None
    return values, params if s.target.feasible(s.settings, s.base, params) else None


def _search(s: Session, pool: concurrent.futures.Executor, progress: Progress) -> bool:
    """The optimiser within the budget; False if interrupted."""
    gen = budgeted(s.target.optimiser(s.settings, s.knobs, s.start_unit), s.settings.budget)
    try:
        batch = next(gen)
        while True:
            cands = [_candidate(s, u) for u in batch]
            recs, ok = _evaluate(s, pool, [(v, p) for v, p in cands if p is not None], "search", progress)
            _save(s)  # a session killed outright still leaves what it evaluated for --resume
            if not ok:
                return False
            rec = iter(recs)
            batch = gen.send([None if p is None or (r := next(rec)) is None else r["fitness"] for _v, p in cands])
    except StopIteration:
        return True


def _start_value(base: EcuParams, k: Knob) -> Any:
    """The knob's value in the start set, clamped into its bounds."""
    v = paramset.flat(base)[k.key][0]
    return v if k.choices else min(k.hi, max(k.lo, v))


def lowest(rows: list[dict]) -> dict | None:
    """The lowest fitness, the earliest of equals."""
    return min(rows, key=lambda r: (r["fitness"], r["n"])) if rows else None


def _best(s: Session) -> dict | None:
    """The pick: the trade-off's for a sweep, else the lowest fitness."""
    search = [r for r in s.records if r["phase"] == "search"]
    if s.target.tradeoff is not None and search:
        return sweep_pick(s.settings, s.target, search)
    return lowest(s.records)


def best_params(s: Session, rec: dict) -> EcuParams:
    if rec["phase"] == "base":
        return s.before
    return paramset.apply(s.base, rec["values"])


def lqr_equivalent(s: Session) -> dict | None:
    """alqg: the best phase-1 record (ALQG reduced to LQR), i.e. what the lqr session would calibrate."""
    start = s.start_values
    return lowest([r for r in s.records if r["phase"] == "search"
                   and all(r["values"][k.key] == start[k.key] for k in s.knobs[len(LQR_KEYS):])])


def variants(s: Session, best: dict) -> dict[str, EcuParams]:
    """The parameter sets the report compares: before, after (and for alqg the LQR it contains)."""
    out = {"before": s.before, "after": best_params(s, best)}
    if s.target.name == "alqg":
        lq = lqr_equivalent(s)
        if lq is not None:
            w = {k: lq["values"][k] for k in LQR_KEYS}
            out["lqr"] = paramset.apply(dataclasses.replace(s.user_base, controller="lqr"), w)
    return out


def _validate(s: Session, pool: concurrent.futures.Executor, best: dict) -> tuple[dict, bool]:
    """Every variant on the tuning set (from the search where it ran in this process) and the held-out set,
    with traces for the overlays: {variant: [tuning runs..., held-out runs...]}."""
    vs = variants(s, best)
    jobs, owner = [], []
    for name, params in vs.items():
        known = _key(params) in s.cache and _key(params) in s.traces
        for held_out in ((True,) if known else (False, True)):
            js = _jobs(s, params, held_out)
            jobs += js
            owner += [(name, held_out)] * len(js)
    results, ok = run_all(pool, experiments.run, jobs)
    if not ok:
        return {}, False
    out: dict[str, list[dict]] = {}
    for name, params in vs.items():
        key = _key(params)
        mine = {h: [results[j] for j, o in enumerate(owner) if o == (name, h)] for h in (False, True)}
        tuning = mine[False] or [{**r, "trace": t} for r, t in zip(s.cache[key]["results"], s.traces[key])]
        out[name] = tuning + mine[True]
    return out, True


def _doc(s: Session, complete: bool) -> dict:
    return {"format": FORMAT, "tool": "acc-hil calibrate", "target": s.target.name, "complete": complete,
            "git_revision": s.revision, "started": s.started, "resumed": s.resumed,
            "settings": s.settings.mapping(), "knobs": [dataclasses.asdict(k) for k in s.knobs],
            "optimiser": optimiser_settings(s.settings, s.target),
            "scenario_seeds": {n: scenarios.load(n).seed for n in s.settings.scenarios + s.settings.validation},
            "scenario_sha256": _fingerprints(s.settings),
            "base_params_toml": hparams.to_toml(s.user_base), "start_params_toml": hparams.to_toml(s.base),
            "identification": s.identification, "evaluations": s.records}


def _save(s: Session) -> None:
    write_json(s.out / SESSION_FILE, _doc(s, False))


def _finish(s: Session, best: dict | None, validation: dict, complete: bool) -> Outcome:
    from calibration.session import report
    doc = _doc(s, complete)
    files = [s.out / SESSION_FILE]
    summary = {"target": s.target.name, "complete": complete, "out_dir": str(s.out),
               "evaluations": sum(r["phase"] != "base" for r in s.records), "budget": s.settings.budget}
    if best is not None:
        before = next(r for r in s.records if r["phase"] == "base")
        source = f"acc-hil calibrate {s.target.name} session {s.out} at {s.revision or 'unknown revision'}"
        after = dataclasses.replace(best_params(s, best), source=source[:400])
        header = (f"acc-hil calibrate {s.target.name}: {'complete' if complete else 'INTERRUPTED, best so far'}; "
                  f"session {s.out}\nonly the values that differ from the base; over a base other than the "
                  f"defaults: acc-hil params merge BASE calibrated.toml -o FULL.toml")
        write_text(s.out / "calibrated.toml", paramset.overlay_toml(s.user_base, after, header))
        files.append(s.out / "calibrated.toml")
        changed = [c for c in paramset.diff(s.user_base, after) if c["key"] != "source"]
        summary.update(fitness_before=before["fitness"], fitness_after=best["fitness"], best_evaluation=best["n"],
                       changed=changed,
                       after_collisions=sum(bool(r.get("collision")) for r in validation.get("after", [])))
        doc.update(best=best["n"], fitness_before=before["fitness"], fitness_after=best["fitness"],
                   validation={name: [{k: v for k, v in r.items() if k != "trace"} for r in rs]
                               for name, rs in validation.items()})
        files += report.write(s, doc, best, changed, validation)
    write_json(s.out / SESSION_FILE, doc)
    summary["files"] = [str(f) for f in files]
    return Outcome(complete=complete, summary=summary)
