"""Running the loop headless and writing what it did: progress, CSV, JSON, summary.

Every experiment drives the same :class:`app.upper.loop.DockingLoop` the console drives, tick by
tick in exact sim time, and records its :class:`app.upper.loop.TickRecord` per tick.
"""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from app.sessions.session import run_tap
from app.upper.loop import DockingLoop, TickRecord
from app.upper.messages import Command

AXES = ("x", "y", "z", "rx", "ry", "rz")


class Progress:
    """A one-line text progress bar on stderr (a line per quarter when not a terminal)."""

    def __init__(self, label: str, total: float, stream=None, width: int = 30):
        self.label, self.total, self.width = label, total, width
        self.stream = stream if stream is not None else sys.stderr
        self._last = -1

    def update(self, value: float) -> None:
        frac = min(1.0, value / self.total) if self.total > 0 else 1.0
        tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        step = int(frac * (50 if tty else 4))  # a log file gets a line per quarter
        if step == self._last:
            return
        self._last = step
        filled = int(frac * self.width)
        bar = "#" * filled + "-" * (self.width - filled)
        lead = "\r" if tty else ""
        self.stream.write(f"{lead}{self.label:<28} [{bar}] {100 * frac:5.1f} %")
        if frac >= 1.0 or not tty:
            self.stream.write("\n")
        self.stream.flush()


def run_loop(
    loop: DockingLoop,
    duration: float,
    label: str = "run",
    stop: Callable[[DockingLoop], bool] | None = None,
    progress: bool = True,
) -> tuple[list[TickRecord], float]:
    """Run ``loop`` for ``duration`` [s] of sim time; returns (records, wall time [s])."""
    tap = run_tap(loop, label)  # --preset / --record of the command line (app/sessions)
    loop.submit(Command.make("run"))
    bar = Progress(label, duration) if progress else None
    records: list[TickRecord] = []
    n_ticks = round(duration / loop.config.control_dt)
    t0 = time.perf_counter()
    for _ in range(n_ticks):
        loop.tick()
        tap.after_tick(loop)
        records.append(loop.record)
        if bar is not None:
            bar.update(loop.t)
        if stop is not None and stop(loop):
            break
    wall = time.perf_counter() - t0
    tap.close()
    if bar is not None:
        bar.update(duration)
    return records, wall


def stack(records: list[TickRecord], field: str) -> np.ndarray:
    """One field of every record as an array (n,) or (n, k)."""
    return np.array([getattr(r, field) for r in records])


def write_csv(path: Path, columns: dict[str, np.ndarray]) -> None:
    """Columns named with their units, e.g. ``"t [s]"``, one row per tick."""
    names = list(columns)
    data = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(names)
        for row in data:
            writer.writerow([f"{v:.9g}" for v in row])


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(path: Path, data: dict) -> None:
    path.write_text(json.dumps(_jsonable(data), indent=2, sort_keys=True) + "\n")


def print_summary(title: str, data: dict, stream=None) -> None:
    """A one-screen summary: ``key  value`` lines."""
    stream = stream if stream is not None else sys.stdout
    stream.write(f"== {title} ==\n")
    for key, value in data.items():
        if isinstance(value, dict):
            continue
        if isinstance(value, float):
            value = f"{value:.4g}"
        stream.write(f"  {key:<32} {value}\n")
    stream.flush()


def out_dir(path) -> Path:
    p = Path(path)
    p.mkdir(parents=True, exist_ok=True)
    return p
