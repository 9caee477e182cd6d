"""`acc-hil compare`: every chosen controller in SIL on the same scenarios and seeds, one table, one figure each.

The table has, per scenario variant and controller, the report's criteria
(distance error, relative speed, following-vehicle acceleration, in m/s² and g),
comfort (jerk p95), mode switches, collision, and the ECU's compute time per
tick. The figures overlay the controllers as the report's Fig. 27/28 do.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from acc_ecu.params import G_MPS2, EcuParams
from calibration.sil import run_sil
from calibration.summary import ecu_series, following_errors, summarize
from dbc import Network
from hilbase.errors import UserError
from vehicle_sim import scenario as scenarios
from vehicle_sim.vehicle import load_vehicle

NOISE_CHOICES = ("on", "off", "both")
DEFAULT_SCENARIOS = ("lead-sinusoidal-noisy",)
COLUMNS = (("rms_distance_error_m", "RMS d_err m", "{:.2f}"), ("max_abs_distance_error_m", "max abs(d_err) m", "{:.2f}"),
           ("rms_rel_speed_mps", "RMS v_rel m/s", "{:.2f}"), ("peak_accel_mps2", "peak abs(a) m/s²", "{:.2f}"),
           ("peak_accel_g", "peak abs(a) g", "{:.3f}"), ("jerk_p95_mps3", "jerk p95 m/s³", "{:.2f}"),
           ("mode_switches", "mode sw.", "{}"), ("collision", "collision", "{}"),
           ("compute_p50_ms", "tick p50 ms", "{:.3f}"), ("compute_p99_ms", "tick p99 ms", "{:.3f}"))


@dataclass
class Trace:
    """What the overlay plot needs from one run."""

    t_s: np.ndarray
    d_err_m: np.ndarray
    accel_mps2: np.ndarray
    v_rel_mps: np.ndarray


def variants(names: list[str], noise: str) -> list:
    """Each scenario with noise forced on, off, or both (same seed either way)."""
    out = []
    for name in names:
        sc = scenarios.load(name)
        for on in ((True, False) if noise == "both" else (noise == "on",)):
            out.append((f"{sc.name} [noise {'on' if on else 'off'}]", dataclasses.replace(sc, noise=on)))
    return out


def run_compare(controllers: list[str], scenario_names: list[str], noise: str,
                params: EcuParams | None = None) -> tuple[list[dict], dict[str, dict[str, Trace]]]:
    """Rows of the table, and per scenario variant the traces of every controller."""
    from acc_ecu.upper import REGISTRY
    unknown = [c for c in controllers if c not in REGISTRY]
    if unknown:
        raise UserError(f"unknown controller '{unknown[0]}'; known: {', '.join(REGISTRY)}")
    if noise not in NOISE_CHOICES:
        raise UserError(f"--noise must be one of {', '.join(NOISE_CHOICES)}")
    base = params or EcuParams()
    network = Network.load()
    cases = variants(scenario_names, noise)
    rows, traces = [], {}
    for label, sc in cases:
        vehicle = load_vehicle(sc.vehicle)
        for name in controllers:
            p = dataclasses.replace(base, controller=name)
            data = run_sil(sc, p, vehicle, 0.01, network)
            series = ecu_series(data.frames, network, data.truth_meta["t0_epoch"])
            s = summarize(sc.name, name, data.truth, data.truth_meta, series, len(data.frames), data.tick)
            a = data.truth["ego_accel_mps2"]
            peak = float(np.max(np.abs(a)))
            rows.append({"scenario": label, "controller": name,
                         **{k: s[k] for k in ("rms_distance_error_m", "max_abs_distance_error_m",
                                              "rms_rel_speed_mps", "jerk_p95_mps3", "mode_switches", "collision")},
                         "peak_accel_mps2": peak, "peak_accel_g": peak / G_MPS2,
                         "compute_p50_ms": s["tick"]["compute_p50_ms"], "compute_p99_ms": s["tick"]["compute_p99_ms"]})
            d_err, v_rel = following_errors(data.truth, series["ACC_STATUS"])
            traces.setdefault(label, {})[name] = Trace(data.truth["t_s"], d_err, a, v_rel)
    return rows, traces


def markdown(rows: list[dict]) -> str:
    out = []
    for label in dict.fromkeys(r["scenario"] for r in rows):
        out += [f"### {label}", "", "| controller | " + " | ".join(h for _, h, _ in COLUMNS) + " |",
                "|---|" + "---:|" * len(COLUMNS)]
        for r in (r for r in rows if r["scenario"] == label):
            cells = ["n/a" if r[k] is None else f.format(r[k]) for k, _, f in COLUMNS]
            out.append(f"| {r['controller']} | " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


def plot(path: Path, label: str, traces: dict[str, Trace]) -> None:
    from calibration.report import plt
    fig, ax = plt.subplots(3, 1, figsize=(10, 9), sharex=True)
    for name, tr in traces.items():
        ax[0].plot(tr.t_s, tr.d_err_m, label=name)
        ax[1].plot(tr.t_s, tr.accel_mps2 / G_MPS2, label=name)
        ax[2].plot(tr.t_s, tr.v_rel_mps, label=name)
    for a, ylabel in zip(ax, ("(a) distance error (m)", "(b) following-vehicle acceleration (g)",
                              "(c) relative speed (m/s)")):
        a.set_ylabel(ylabel)
        a.grid(True, alpha=0.3)
        a.legend(loc="upper right", fontsize=8)
    ax[0].set_title(label)
    ax[-1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def write(out: Path, rows: list[dict], traces: dict[str, dict[str, Trace]]) -> list[Path]:
    """comparison.md, comparison.json and one overlay figure per scenario variant."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"cannot create the output folder {out}: {e.strerror}") from None
    files = [out / "comparison.md", out / "comparison.json"]
    files[0].write_text(markdown(rows))
    files[1].write_text(json.dumps(rows, indent=2))
    for label, tr in traces.items():
        slug = label.replace(" [noise ", "_noise-").rstrip("]")
        path = out / f"compare_{slug}.png"
        plot(path, label, tr)
        files.append(path)
    return files
