"""What the link's one period of transport delay does to a docking run (physics, not speed).

Run: ``stewart-dock bench link_latency_docking [--insert-times 4 8 15] [--delays 0 1]``

Over the link the Command answering State k drives period k+1 (docs/protocol.md 1): the
admittance loop's force feedback is one control period (5 ms) later than in the embedded loop.
This runs the docking scenario on the embedded lower computer with the upper computer's
command held back by ``d`` periods (0: the embedded loop; 1: the link's delay, nothing else
of the link), for several insertion times (the default docking run inserts in 15 s), with
the fixed segment misaligned by 2 mm, -1 mm, 0.3 deg, 0, 0.2 deg, and prints the peak contact
force, whether and when it docked, and the faults. Deterministic: one run per case.
"""

from __future__ import annotations

import argparse

import numpy as np

from app.lower.embedded import EmbeddedLower
from app.lower.interface import LegCommand
from app.upper.loop import DockingLoop, LoopConfig
from app.upper.messages import Command
from app.upper.world import DockingCell, Misalignment

MISALIGNMENT = "2,-1,0.3,0,0.2"


class DelayedLower:
    """An EmbeddedLower whose commands take effect ``delay`` periods late (the first
    ``delay`` periods hold the measured legs)."""

    def __init__(self, inner: EmbeddedLower, delay: int):
        self.inner, self.delay, self.queue = inner, delay, []

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def period(self, command, injected):
        self.queue.append(command)
        if len(self.queue) > self.delay:
            command = self.queue.pop(0)
        else:
            legs = self.inner.measure().leg_lengths
            command = LegCommand(legs, np.zeros(6), np.zeros(6))
        return self.inner.period(command, injected)


def run(insert_time: float, delay: int) -> dict:
    args = (("wait", 0.2), ("approach_time", 1.0), ("insert_time", insert_time), ("tail", 0.5))
    cfg = LoopConfig(
        scenario="docking", scenario_args=args, misalignment=Misalignment.parse(MISALIGNMENT)
    )
    inner = EmbeddedLower(DockingCell(misalignment=cfg.misalignment), seed=cfg.seed)
    loop = DockingLoop(cfg, lower=DelayedLower(inner, delay))
    loop.submit(Command.make("run"))
    peak, docked = 0.0, None
    for _ in range(round(loop.scenario.duration / cfg.control_dt)):
        loop.tick()
        peak = max(peak, loop.record.contact_force_max)
        if docked is None and inner.phase.value == "docked":
            docked = loop.t
    return {"peak_n": peak, "docked_s": docked, "phase": inner.phase.value, "faults": loop.faults}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--insert-times", type=float, nargs="+", default=[4.0, 8.0, 15.0])
    p.add_argument("--delays", type=int, nargs="+", default=[0, 1])
    a = p.parse_args()
    print(f"{'insert [s]':>10} {'delay':>5} {'peak [N]':>9} {'docked at [s]':>13}  phase, faults")
    for insert_time in a.insert_times:
        for delay in a.delays:
            r = run(insert_time, delay)
            docked = f"{r['docked_s']:.3f}" if r["docked_s"] is not None else "-"
            print(
                f"{insert_time:10.1f} {delay:5d} {r['peak_n']:9.1f} {docked:>13}  "
                f"{r['phase']}, {r['faults']}",
                flush=True,
            )


if __name__ == "__main__":
    main()
