"""The embedded lower computer against the loop before the split, measured in one run.

Run: ``stewart-dock bench lower-split [--before 678bb25] [--runs 9] [--ticks 3400]
[--lockstep CHUNK]``

``--lockstep 100``: both trees run in one long-lived process each, stepped in turn 100 ticks
at a time over the same docking runs; the figure is the median over chunk pairs of the
ratio of their median per-tick cost (a pair covers the same sim stretch within a fraction of
a second, so a loaded machine's swings cancel). Without it:

Checks out ``--before`` (the loop before app/lower/ existed) into a git worktree under
/tmp (once; its numba cache is built by an untimed warm-up run) and then runs, alternately
in fresh processes of the same interpreter, the before tree and this tree ``--runs`` times
each one default docking run of ``--ticks`` 5 ms ticks (17 s, docked at ~16 s), its records
kept as the experiments keep them. Per run: the median wall time and the median CPU time
(the thread's) of one ``DockingLoop.tick()`` during the approach (0.5-3.5 s) and in contact
(from 9 s), and the whole run's sim seconds per wall second and per CPU second (the
process's). Prints each figure's median per tree and the ratio after / before of the
medians, so both trees see the same minutes of the shared machine; the CPU figures are the
ones to trust when other work preempts the runs (a preempted tick costs wall time, not CPU
time). It also prints both runs' docking (time docked, peak contact force), which the split
changes through the servo's feed-forward (nominal model at the measured pose instead of the
reference pose).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

_RUN = r"""
import json, sys, time
import numpy as np
from app.upper.loop import DockingLoop, LoopConfig
from app.upper.messages import Command
n, dt = int(sys.argv[1]), 0.005
loop = DockingLoop(LoopConfig(scenario="docking"))
loop.submit(Command.make("run"))
wall, cpu, records = np.empty(n), np.empty(n), []
w0, c0 = time.perf_counter(), time.process_time()
for i in range(n):
    a, b = time.perf_counter_ns(), time.thread_time_ns()
    loop.tick()
    cpu[i], wall[i] = time.thread_time_ns() - b, time.perf_counter_ns() - a
    records.append(loop.record)  # as app/experiments/recording.run_loop keeps them
w1, c1 = time.perf_counter(), time.process_time()
approach, contact = slice(round(0.5 / dt), round(3.5 / dt)), slice(round(9.0 / dt), n)
print(json.dumps({
    "approach_us": float(np.median(wall[approach])) * 1e-3,
    "contact_us": float(np.median(wall[contact])) * 1e-3,
    "approach_cpu_us": float(np.median(cpu[approach])) * 1e-3,
    "contact_cpu_us": float(np.median(cpu[contact])) * 1e-3,
    "sim_per_wall": n * dt / (w1 - w0), "sim_per_cpu": n * dt / (c1 - c0),
    "phase": loop.phase.value,
    "docked_at": next((r.t for r in records if r.phase == "docked"), None),
    "peak_contact_N": max(r.contact_force_max for r in records),
}))
"""


_WORKER = r"""
import json, sys, time
import numpy as np
from app.upper.loop import DockingLoop, LoopConfig
from app.upper.messages import Command
loop, records = None, []
for line in sys.stdin:
    n = int(line)
    if n == 0:  # a fresh docking run
        loop, records = DockingLoop(LoopConfig(scenario="docking")), []
        loop.submit(Command.make("run"))
        print(json.dumps({}), flush=True)
        continue
    cpu, wall = np.empty(n), np.empty(n)
    for i in range(n):
        a, b = time.perf_counter_ns(), time.thread_time_ns()
        loop.tick()
        cpu[i], wall[i] = time.thread_time_ns() - b, time.perf_counter_ns() - a
        records.append(loop.record)
    print(json.dumps({"cpu_us": float(np.median(cpu)) * 1e-3,
                      "wall_us": float(np.median(wall)) * 1e-3,
                      "phase": loop.phase.value,
                      "peak": max(r.contact_force_max for r in records)}), flush=True)
"""


def lockstep(trees: dict[str, Path], runs: int, ticks: int, chunk: int) -> None:
    """Both trees in one long-lived process each, stepped in turn ``chunk`` ticks at a time
    over the same docking run: each pair of chunks covers the same sim stretch within a
    fraction of a second of wall time, so the machine's load cancels in their ratio."""
    procs = {
        name: subprocess.Popen(
            [sys.executable, "-c", _WORKER],
            cwd=tree,
            text=True,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env={"PYTHONPATH": str(tree), "PATH": "/usr/bin:/bin"},
        )
        for name, tree in trees.items()
    }

    def ask(name: str, n: int) -> dict:
        proc = procs[name]
        proc.stdin.write(f"{n}\n")
        proc.stdin.flush()
        return json.loads(proc.stdout.readline())

    ratios: dict[str, list[float]] = {"cpu_us": [], "wall_us": []}
    per: dict[str, dict[str, list[float]]] = {n: {"cpu_us": [], "wall_us": []} for n in trees}
    try:
        for run in range(runs + 1):  # run 0 warms the processes (imports, caches): not kept
            for name in trees:
                ask(name, 0)
            order = list(trees) if run % 2 else list(trees)[::-1]
            for _ in range(ticks // chunk if run else 2):
                got = {name: ask(name, chunk) for name in order}
                if run == 0:
                    continue
                for key in ratios:
                    ratios[key].append(got["after"][key] / got["before"][key])
                    for name in trees:
                        per[name][key].append(got[name][key])
            if run:
                print(
                    f"  run {run}: "
                    + ", ".join(
                        f"{n} {got[n]['phase']} peak {got[n]['peak']:.1f} N" for n in trees
                    ),
                    flush=True,
                )
    finally:
        for proc in procs.values():
            proc.stdin.close()
            proc.wait(timeout=60)
    print(f"lockstep, {runs} docking runs x {ticks // chunk} chunks of {chunk} ticks each:")
    for key, label in (("cpu_us", "CPU"), ("wall_us", "wall")):
        r = np.array(ratios[key])
        a, b = (float(np.median(per[n][key])) for n in ("before", "after"))
        print(
            f"  median per-tick {label:<4} cost, after / before, chunk by chunk: median "
            f"{np.median(r):.3f} (quartiles {np.percentile(r, 25):.3f}-"
            f"{np.percentile(r, 75):.3f}); medians before {a:.1f} us, after {b:.1f} us"
        )


def _tree(commit: str) -> Path:
    """A detached worktree of ``commit`` under /tmp (made once)."""
    sha = subprocess.run(
        ["git", "rev-parse", "--short", commit], cwd=ROOT, capture_output=True, text=True,
        check=True,
    ).stdout.strip()  # fmt: skip
    path = Path(f"/tmp/stewart-dock-before-{sha}")
    if not (path / "app" / "loop.py").is_file():
        subprocess.run(
            ["git", "worktree", "add", "--detach", "-f", str(path), sha], cwd=ROOT, check=True
        )
    return path


def _run(tree: Path, ticks: int) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", _RUN, str(ticks)], cwd=tree, capture_output=True, text=True,
        env={"PYTHONPATH": str(tree), "PATH": "/usr/bin:/bin"}, timeout=3600,
    )  # fmt: skip
    if out.returncode != 0:
        raise SystemExit(f"run in {tree} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(before: str, runs: int, ticks: int) -> None:
    trees = {"before": _tree(before), "after": ROOT}
    print(f"before: {before} at {trees['before']}; after: this tree ({ROOT})")
    for tree in trees.values():  # numba caches built, imports warm: not timed
        _run(tree, 50)
    results: dict[str, list[dict]] = {name: [] for name in trees}
    for k in range(runs):
        for name, tree in trees.items():  # alternately: both see the same minutes
            results[name].append(_run(tree, ticks))
            r = results[name][-1]
            print(
                f"  run {k + 1} {name:<6}: per tick approach {r['approach_us']:6.1f} us "
                f"({r['approach_cpu_us']:6.1f} CPU), contact {r['contact_us']:6.1f} us "
                f"({r['contact_cpu_us']:6.1f} CPU); run {r['sim_per_wall']:5.2f} sim s / wall s, "
                f"{r['sim_per_cpu']:5.2f} per CPU s",
                flush=True,
            )
    print(f"medians of {runs} runs each (after / before):")
    for key, unit in (
        ("approach_us", "us per tick, approach (wall)"),
        ("approach_cpu_us", "us per tick, approach (CPU)"),
        ("contact_us", "us per tick, contact (wall)"),
        ("contact_cpu_us", "us per tick, contact (CPU)"),
        ("sim_per_wall", "sim s / wall s, whole run"),
        ("sim_per_cpu", "sim s / CPU s, whole run"),
    ):
        a, b = (float(np.median([r[key] for r in results[n]])) for n in ("before", "after"))
        print(f"  {unit:<30} before {a:7.2f}  after {b:7.2f}  ratio {b / a:.3f}")
    for name in trees:
        r = results[name][0]
        print(
            f"  {name:<6} docking: {r['phase']}, docked at {r['docked_at']} s, peak contact "
            f"{r['peak_contact_N']:.1f} N"
        )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", default="678bb25", help="the commit before the split")
    parser.add_argument("--runs", type=int, default=9)
    parser.add_argument("--ticks", type=int, default=3400, help="5 ms ticks per run")
    parser.add_argument(
        "--lockstep", type=int, default=0, metavar="CHUNK",
        help="instead: both trees stepped in turn CHUNK ticks at a time (robust under load)",
    )  # fmt: skip
    args = parser.parse_args()
    if args.lockstep:
        trees = {"before": _tree(args.before), "after": ROOT}
        print(f"before: {args.before} at {trees['before']}; after: this tree ({ROOT})")
        lockstep(trees, args.runs, args.ticks, args.lockstep)
    else:
        main(args.before, args.runs, args.ticks)
