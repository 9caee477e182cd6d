"""What a process cost: CPU seconds against wall seconds since it started, and stats files written whole."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path


class Usage:
    def __init__(self) -> None:
        self._cpu0, self._wall0 = time.process_time(), time.monotonic()

    def summary(self) -> dict[str, float]:
        cpu, wall = time.process_time() - self._cpu0, time.monotonic() - self._wall0
        return {"cpu_s": cpu, "wall_s": wall, "cpu_fraction": cpu / wall if wall > 0 else 0.0}


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write to a temporary file beside ``path``, then rename: a reader never sees half a file."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, p)


def write_json(path: str | os.PathLike, data: dict) -> None:
    write_text(path, json.dumps(data, indent=2))
