"""A stall detector to run beside real-time runs: a process that only sleeps 1 ms in a loop.

Any gap between its wake-ups far beyond 1 ms is time the machine did not give
it: with a process that needs nothing else, that is the host (a shared VM's
hypervisor, the kernel), not the project. ``python -m benchmarks.stalls OUT.json``
records every gap above ``--threshold-ms`` with its wall-clock time until
SIGTERM/SIGINT, then writes them.
"""

from __future__ import annotations

import argparse
import json
import signal
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--threshold-ms", type=float, default=5.0)
    args = ap.parse_args()
    stop = []
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.append(1))
    threshold = args.threshold_ms / 1e3
    stalls: list[dict] = []
    t0 = last = time.monotonic()
    wall0 = time.time()
    while not stop:
        time.sleep(0.001)
        now = time.monotonic()
        gap = now - last
        if gap > threshold:
            stalls.append({"epoch_s": wall0 + (last - t0), "gap_ms": gap * 1e3})
        last = now
    with open(args.out, "w") as f:
        json.dump({"start_epoch_s": wall0, "wall_s": time.monotonic() - t0, "threshold_ms": args.threshold_ms,
                   "stalls": stalls}, f, indent=2)


if __name__ == "__main__":
    main()
