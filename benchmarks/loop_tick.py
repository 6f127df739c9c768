"""Cost of one 5 ms ``DockingLoop.tick()`` in the docking scenario, and of a whole docking run.

Run: ``python benchmarks/loop_tick.py [--ticks 2000] [--repeats 3] [--runs 7] [--no-run]``

Prints the median wall time of one tick during the approach (no contact, 0.5-3.5 s of sim) and
during contact (pins in the holes, from 9 s of sim), each the median over ``--repeats`` runs of
``--ticks`` ticks, and the simulated seconds per wall second of ``--runs`` full default docking
runs (``app.experiments.docking.simulate``) with their median. The target is 20 sim s per wall
s (<= 250 us per tick). The machine is shared: whole runs on it vary by +-20 % from minute to
minute, so trust the median of several runs, and compare code by ratios measured in one run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from app.upper.loop import DockingLoop, LoopConfig
from app.upper.messages import Command

CONTROL_DT = 0.005


def _loop_at(t_start: float) -> DockingLoop:
    loop = DockingLoop(LoopConfig(scenario="docking"))
    loop.submit(Command.make("run"))
    for _ in range(round(t_start / CONTROL_DT)):
        loop.tick()
    return loop


def tick_cost(t_start: float, ticks: int, repeats: int) -> tuple[float, str, str]:
    """(median cost of one tick [us], phase at start, phase at end) from sim time ``t_start``.

    Each repeat replays the same stretch on a fresh loop (the run is deterministic).
    """
    medians = []
    for _ in range(repeats):
        loop = _loop_at(t_start)
        phase0 = loop.phase.value
        times = np.empty(ticks)
        for i in range(ticks):
            t0 = time.perf_counter_ns()
            loop.tick()
            times[i] = time.perf_counter_ns() - t0
        medians.append(float(np.median(times)) * 1e-3)
    return float(np.median(medians)), phase0, loop.phase.value


def main(ticks: int = 2000, repeats: int = 3, runs: int = 7) -> None:
    print(f"DockingLoop.tick() (5 ms, 5 plant substeps), median of {repeats} x {ticks} ticks")
    for label, t_start, n in (("approach", 0.5, min(ticks, 600)), ("contact", 9.0, ticks)):
        us, a, b = tick_cost(t_start, n, repeats)
        print(
            f"  {label:<9} t0 = {t_start:4.1f} s ({a} -> {b}): {us:7.1f} us per tick"
            f"  ({CONTROL_DT * 1e6 / us:5.1f} sim s / wall s)"
        )
    if runs:
        from app.experiments.docking import simulate

        rates = []
        for _ in range(runs):
            summary = simulate(progress=False)[0]
            rates.append(summary["sim_seconds_per_wall_second"])
            print(
                f"  full docking run: {summary['sim_time_s']:.2f} s sim in "
                f"{summary['wall_time_s']:.2f} s wall = {rates[-1]:.2f} sim s / wall s "
                f"(docked {summary['docked']}, final phase {summary['final_phase']})"
            )
        print(f"  median of {runs} full runs: {float(np.median(rates)):.2f} sim s / wall s")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--runs", type=int, default=7, help="full docking runs (median)")
    parser.add_argument("--no-run", action="store_true", help="skip the full docking runs")
    args = parser.parse_args()
    main(args.ticks, args.repeats, 0 if args.no_run else args.runs)
