"""One default session of each calibration target, as a user starts it: wall time, evaluations per second,
fitness before and after.

Each session runs ``acc-hil calibrate TARGET`` in a subprocess on every core (``--workers 0``) into
``benchmarks/sessions/calibrate-TARGET/`` (kept, with its report.html). What bounds a session is printed beside
it: SIL runs per evaluation and simulated seconds per run, so wall time = evaluations x runs x run time /
workers, plus the before/after runs. ``python -m benchmarks.calibrate [TARGET ...]``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from calibration.session.targets import TARGETS

RUNS_DIR = Path(__file__).resolve().parent / "sessions"


def session(target: str) -> dict:
    out = RUNS_DIR / f"calibrate-{target}"
    if out.exists():
        shutil.rmtree(out)
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "calibration", "calibrate", target, "--out", str(out), "--json"],
                       capture_output=True, text=True)
    wall = time.monotonic() - t0
    if r.returncode != 0:
        return {"exit_status": r.returncode, "wall_s": wall, "error": r.stderr.strip().splitlines()[-1:]}
    summary = json.loads(r.stdout)
    doc = json.loads((out / "session.json").read_text())
    runs = len(doc["evaluations"][0]["results"])
    return {"exit_status": 0, "wall_s": wall, "evaluations": summary["evaluations"],
            "evaluations_per_s": summary["evaluations"] / wall, "runs_per_evaluation": runs,
            "fitness_before": summary["fitness_before"], "fitness_after": summary["fitness_after"],
            "workers": os.cpu_count(), "changed": {c["key"]: [c["a"], c["b"]] for c in summary["changed"]
                                                   if c["key"] != "source"}}


def main(argv: list[str]) -> dict:
    targets = argv or list(TARGETS)
    results = {}
    for t in targets:
        results[t] = res = session(t)
        print(f"{t}: {json.dumps(res)}", flush=True)
    return results


if __name__ == "__main__":
    main(sys.argv[1:])
