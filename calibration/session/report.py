"""A session's evidence: convergence, the trade-off (sweeps), before/after overlays and KPI tables, as PNG
figures and one self-contained report.html (figures inlined, no network)."""

from __future__ import annotations

import base64
import dataclasses
import html
import math
from pathlib import Path

from calibration.report import plt
from calibration.session.targets import PENALTY, costs
from hilbase.usage import write_text

STEP_COLUMNS = (("rise_s", "rise 10-90 % s", "{:.3f}"), ("overshoot", "overshoot %", "{:.1%}"),
                ("iae_mps", "IAE m/s", "{:.3f}"))
SCENARIO_COLUMNS = (("rms_distance_error_m", "RMS d_err m", "{:.2f}"), ("rms_rel_speed_mps", "RMS v_rel m/s", "{:.2f}"),
                    ("jerk_p95_mps3", "jerk p95 m/s³", "{:.2f}"),
                    ("accel_tracking_rms_mps2", "accel tracking RMS m/s²", "{:.3f}"),
                    ("actuator_switches", "actuator sw.", "{}"),
                    ("actuator_alternations", "throttle/brake alt.", "{}"), ("ccs_acc_switches", "CCS/ACC sw.", "{}"),
                    ("gap_overshoot_m", "gap overshoot m", "{:.2f}"), ("min_gap_m", "min gap m", "{:.1f}"),
                    ("collision", "collision", "{}"))
COLOURS = {"before": "#888888", "after": "#1f77b4", "lqr": "#d62728"}


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-." else "_" for c in text).strip("_")


def convergence(path: Path, records: list[dict], title: str) -> None:
    rows = [r for r in records if r["phase"] != "base"]
    base = next((r for r in records if r["phase"] == "base"), None)
    fig, ax = plt.subplots(figsize=(8, 4))
    xs = [k + 1 for k in range(len(rows))]
    fits = [r["fitness"] for r in rows]
    best, b = [], math.inf
    for f in fits:
        b = min(b, f)
        best.append(b)
    ax.plot(xs, fits, "o", ms=3, alpha=0.5, label="evaluation")
    ax.step(xs, best, where="post", label="best so far")
    if base is not None:
        ax.axhline(base["fitness"], color="grey", ls=":", label="before (base)")
    finite = [f for f in fits + ([base["fitness"]] if base else []) if f < PENALTY / 2]  # penalised ones off-scale
    if finite:
        lo, hi = min(finite), max(finite)
        ax.set_ylim(lo - 0.05 * (hi - lo + 1e-9), hi + 0.1 * (hi - lo + 1e-9))
    ax.set_xlabel("evaluation")
    ax.set_ylabel("fitness (lower is better)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def tradeoff(path: Path, records: list[dict], key: str, a: str, b: str, pick_n: int) -> None:
    rows = [r for r in records if r["phase"] == "search"]
    xs = [r["values"][key] for r in rows]
    ca = [costs(r["results"])[a] for r in rows]
    cb = [costs(r["results"])[b] for r in rows]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    ax[0].plot(ca, cb, "o-", alpha=0.7)
    for x, u, v, r in zip(xs, ca, cb, rows):
        ax[0].annotate(f"{x:.3g}", (u, v), fontsize=7, xytext=(3, 3), textcoords="offset points")
        if r["n"] == pick_n:
            ax[0].plot([u], [v], "r*", ms=14, label=f"pick {key} = {x:.4g}")
    ax[0].set_xlabel(a)
    ax[0].set_ylabel(b)
    ax[0].set_title("trade-off (labels: " + key.split(".")[-1] + ")")
    ax[0].legend(fontsize=8)
    ax2 = ax[1].twinx()
    ax[1].plot(xs, ca, "o-", color="#1f77b4", label=a)
    ax2.plot(xs, cb, "s-", color="#ff7f0e", label=b)
    pick_x = next(r["values"][key] for r in rows if r["n"] == pick_n) if any(r["n"] == pick_n for r in rows) else None
    if pick_x is not None:
        ax[1].axvline(pick_x, color="red", ls=":")
    ax[1].set_xlabel(key)
    ax[1].set_ylabel(a, color="#1f77b4")
    ax2.set_ylabel(b, color="#ff7f0e")
    for x in ax:
        x.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def overlay(path: Path, label: str, traces: dict[str, dict]) -> None:
    """Before/after (and lqr) of one scenario or step: gap and desired gap, acceleration and demand."""
    if "gap_m" not in next(iter(traces.values())):
        fig, ax = plt.subplots(figsize=(8, 3.5))
        for name, tr in traces.items():
            ax.plot(tr["t_s"], tr["accel_mps2"], color=COLOURS.get(name), label=name)
        ax.set_xlabel("time since the step (s)")
        ax.set_ylabel("a - a0 (m/s²)")
        axes = [ax]
    else:
        fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        for name, tr in traces.items():
            c = COLOURS.get(name)
            axes[0].plot(tr["t_s"], _nan(tr["gap_m"]), color=c, label=f"gap, {name}")
            axes[0].plot(tr["t_s"], _nan(tr["desired_gap_m"]), color=c, ls=":", label=f"desired gap, {name}")
            axes[1].plot(tr["t_s"], tr["accel_mps2"], color=c, label=name)
        axes[0].set_ylabel("m")
        axes[1].set_ylabel("acceleration (m/s²)")
        axes[1].set_xlabel("scenario time (s)")
    axes[0].set_title(label)
    for a in axes:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _nan(xs: list) -> list[float]:
    return [math.nan if x is None else x for x in xs]


def _cell(v, fmt: str) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "YES" if v else "no"
    return fmt.format(v)


def kpi_table(validation: dict[str, list[dict]], n_tuning: int) -> str:
    """Rows per experiment and variant; the first ``n_tuning`` experiments are the tuning ones, the rest held
    out."""
    names = list(validation)
    first = validation[names[0]]
    out = []
    for k, r0 in enumerate(first):
        cols = STEP_COLUMNS if "rise_s" in r0 else SCENARIO_COLUMNS
        role = "tuning" if k < n_tuning else "held out"
        out.append(f"<h3>{html.escape(r0['label'])} <small>({role})</small></h3><table><tr><th></th>"
                   + "".join(f"<th>{h}</th>" for _, h, _ in cols) + "</tr>")
        for name in names:
            r = validation[name][k]
            out.append(f"<tr><td><b>{name}</b></td>" + "".join(f"<td>{_cell(r.get(c), f)}</td>" for c, _, f in cols)
                       + "</tr>")
        out.append("</table>")
    return "\n".join(out)


def _range(c: dict) -> str:
    return "" if c["lo"] is None and c["hi"] is None else f"[{c['lo']}, {c['hi']}]"


def _img(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f"<p><img alt='{html.escape(path.name)}' src='data:image/png;base64,{data}'></p>"


def write(s, doc: dict, best: dict, changed: list[dict], validation: dict) -> list[Path]:
    """The figures as PNG and report.html beside session.json (``s``: the runner's Session; ``changed``: the
    parameters the calibrated set changes; ``validation``: {variant: [tuning runs..., held-out runs...]})."""
    out = s.out
    files = [out / "convergence.png"]
    convergence(files[0], s.records, f"acc-hil calibrate {s.target.name}")
    if s.target.tradeoff is not None and any(r["phase"] == "search" for r in s.records):
        files.append(out / "tradeoff.png")
        tradeoff(files[-1], s.records, s.knobs[0].key, *s.target.tradeoff, best["n"])
    n_tuning = len(s.records[0]["results"]) if s.records else 0
    if validation:
        first = next(iter(validation.values()))
        for k, r0 in enumerate(first):
            traces = {name: rs[k]["trace"] for name, rs in validation.items() if "trace" in rs[k]}
            role = "tuning" if k < n_tuning else "held-out"
            files.append(out / f"overlay_{role}_{_slug(r0['label'])}.png")
            overlay(files[-1], f"{r0['label']} ({role})", traces)
    rows = "".join(f"<tr><td>{html.escape(c['key'])}</td><td>{html.escape(repr(c['a']))}</td>"
                   f"<td>{html.escape(repr(c['b']))}</td><td>{html.escape(c['unit'])}</td><td>{_range(c)}</td></tr>"
                   for c in changed)
    st = dataclasses.asdict(s.settings)
    state = "complete" if doc["complete"] else "INTERRUPTED: best so far"
    ident = doc.get("identification")
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>acc-hil calibrate {s.target.name}</title>
<style>body{{font-family:sans-serif;margin:2em;max-width:1100px}}table{{border-collapse:collapse;font-size:13px;
margin-bottom:1em}}td,th{{border:1px solid #ccc;padding:3px 6px;text-align:left}}img{{max-width:100%}}</style>
</head><body>
<h1>Calibration session: {s.target.name}</h1>
<p>{html.escape(s.target.summary)}. <b>{state}</b>; {sum(r['phase'] != 'base' for r in s.records)} of
{st['budget']} evaluations, seed {st['seed']}, revision {html.escape(str(doc['git_revision']))}.</p>
<p>Fitness before <b>{doc['fitness_before']:.5g}</b>, after <b>{doc['fitness_after']:.5g}</b>
(evaluation {best['n']}). Tuning: {html.escape(', '.join(st['scenarios']) or 'step experiments at '
    + ', '.join(f'{v:g}' for v in st['speeds_kph']) + ' km/h')}; held out:
{html.escape(', '.join(st['validation']) or 'none')}.</p>
{'<p>K_u and T_u identified first: ' + html.escape(str(ident)) + '</p>' if ident else ''}
<h2>Parameters changed</h2>
<table><tr><th>parameter</th><th>before</th><th>after</th><th>unit</th><th>declared range</th></tr>{rows}</table>
<h2>Convergence</h2>{_img(files[0])}
{('<h2>Trade-off</h2>' + _img(out / 'tradeoff.png')) if (out / 'tradeoff.png') in files else ''}
<h2>Before / after</h2>
{kpi_table(validation, n_tuning) if validation else '<p>no before/after runs (interrupted)</p>'}
{''.join(_img(f) for f in files if f.name.startswith('overlay_'))}
</body></html>
"""
    files.append(out / "report.html")
    write_text(files[-1], page)
    return files
