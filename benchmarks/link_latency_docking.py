"""What the link's one period of transport delay does to a docking run (physics, not speed).

Run: ``stewart-dock bench link_latency_docking [--insert-times 4 8 15] [--delays 0 1]
[--substep-delays 0 1 2 3 5] [--misalignment X,Z,RX,RY,RZ]``

Over the link the Command answering State k drives period k from the first 1 ms substep
that starts after it arrived (docs/protocol.md 1), one round trip after State k; a lower
computer that applied it at the next boundary (the protocol's first timing) delayed it by a
whole period. This runs the docking scenario on the embedded lower computer with the upper
computer's command held back by ``d`` periods (``--delays``: 0 the embedded loop, 1 the old
boundary timing), or by ``d`` substeps (``--substep-delays``: the command of period k takes
effect from substep d of period k, the substeps before it coasting on the last command, as
lower-sim does; 5 substeps is one period), nothing else of the link, for several insertion
times (the default docking run inserts in 15 s), with the fixed segment misaligned by
``--misalignment`` (default 2 mm, -1 mm, 0.3 deg, 0, 0.2 deg; "default" is the docking
experiment's own), and prints the peak contact force, whether and when it docked, and the
faults. Deterministic: one run per case.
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


def coasting(command: LegCommand, period: float) -> LegCommand:
    """``command`` extrapolated from the end of its period at the rate it had there (zero
    acceleration): what lower-sim's rules follow until the next command arrives."""
    a = command.accel_ref
    length = command.length_ref + command.rate_ref * period + 0.5 * a * period * period
    return LegCommand(length, command.rate_ref + a * period, np.zeros(6), mode=command.mode)


class DelayedLower:
    """An EmbeddedLower whose commands take effect ``substeps`` substeps late: held back by
    ``substeps // n_sub`` periods (the first of them hold the measured legs), then taking
    effect at substep ``substeps % n_sub`` of the period, the substeps before it coasting on
    the command before."""

    def __init__(self, inner: EmbeddedLower, substeps: int):
        self.inner, self.queue, self.last = inner, [], None
        self.delay, self.switch = divmod(substeps, inner.n_sub)

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def period(self, command, injected):
        self.queue.append(command)
        if len(self.queue) > self.delay:
            command = self.queue.pop(0)
        else:
            legs = self.inner.measure().leg_lengths
            command = LegCommand(legs, np.zeros(6), np.zeros(6))
        if not self.switch or self.last is None:
            m = self.inner.period(command, injected)
        else:
            before = coasting(self.last, self.inner.n_sub * self.inner.plant_dt)
            m = self.inner.period_switching(before, command, self.switch, injected)
        self.last = command
        return m


def run(insert_time: float | None, substeps: int, misalignment: str = MISALIGNMENT) -> dict:
    """One docking run; ``insert_time`` None: the docking experiment's own scenario."""
    args = (("wait", 0.2), ("approach_time", 1.0), ("insert_time", insert_time), ("tail", 0.5))
    if insert_time is None:
        args = ()
    mis = Misalignment() if misalignment == "default" else Misalignment.parse(misalignment)
    cfg = LoopConfig(scenario="docking", scenario_args=args, misalignment=mis)
    inner = EmbeddedLower(DockingCell(misalignment=cfg.misalignment), seed=cfg.seed)
    loop = DockingLoop(cfg, lower=DelayedLower(inner, substeps))
    loop.submit(Command.make("run"))
    peak, docked, window = 0.0, None, 0.0
    for _ in range(round(loop.scenario.duration / cfg.control_dt)):
        loop.tick()
        peak = max(peak, loop.record.contact_force_max)
        if docked is None and inner.phase.value == "docked":
            docked = loop.t
        if docked is None or loop.t <= docked + 1.0:
            window = peak  # the docking experiment's window: until 1 s after docked
    return {
        "peak_n": peak,
        "peak_1s_n": window,
        "docked_s": docked,
        "phase": inner.phase.value,
        "faults": loop.faults,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--insert-times", type=float, nargs="+", default=[4.0, 8.0, 15.0])
    p.add_argument("--delays", type=int, nargs="+", default=[0, 1], help="[periods]")
    p.add_argument("--substep-delays", type=int, nargs="*", default=[], help="[substeps]")
    p.add_argument("--misalignment", default=MISALIGNMENT, help='X,Z,RX,RY,RZ or "default"')
    p.add_argument(
        "--experiment-run",
        action="store_true",
        help="the docking experiment's own scenario (3 s approach, 15 s insertion) instead",
    )
    a = p.parse_args()
    insert_times = [None] if a.experiment_run else a.insert_times
    n_sub = LoopConfig().n_sub
    delays = sorted({d * n_sub for d in a.delays} | set(a.substep_delays))
    print(f"misalignment {a.misalignment}; delay in ms (substeps of 1 ms; {n_sub} = a period)")
    print(
        f"{'insert [s]':>10} {'delay':>5} {'peak [N]':>9} {'to +1 s':>8} {'docked at [s]':>13}"
        "  phase, faults"
    )
    for insert_time in insert_times:
        for delay in delays:
            r = run(insert_time, delay, a.misalignment)
            docked = f"{r['docked_s']:.3f}" if r["docked_s"] is not None else "-"
            label = "exp." if insert_time is None else f"{insert_time:.1f}"
            print(
                f"{label:>10} {delay:5d} {r['peak_n']:9.1f} {r['peak_1s_n']:8.1f} {docked:>13}  "
                f"{r['phase']}, {r['faults']}",
                flush=True,
            )


if __name__ == "__main__":
    main()
