"""The embedded lower computer against the loop before the split, measured in one run.

Run: ``stewart-dock bench lower-split [--before 678bb25] [--runs 5] [--ticks 1000]``

Checks out ``--before`` (the loop before app/lower/ existed) into a git worktree under
/tmp (once; its numba cache is built by an untimed warm-up run) and then runs, alternately
in fresh processes of the same interpreter, the before tree and this tree ``--runs`` times
each: per run the median wall time of one ``DockingLoop.tick()`` during the approach (from
0.5 s) and in contact (from 9 s), as benchmarks/loop_tick.py measures them, and a whole
default docking run (``app.experiments.docking.simulate``) in sim seconds per wall second.
Prints each figure's median per tree and the ratio after / before of the medians, so both
trees see the same minutes of the shared machine. It also prints the docking summaries of
both (time docked, peak contact force), which the split may change through the servo's
feed-forward (nominal model at the measured pose instead of the reference pose).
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
sys.path.insert(0, "benchmarks")
import loop_tick
from app.experiments.docking import simulate
ticks = int(sys.argv[1])
approach = loop_tick.tick_cost(0.5, min(ticks, 600), 1)[0]
contact = loop_tick.tick_cost(9.0, ticks, 1)[0]
summary = simulate(progress=False)[0]
print(json.dumps({"approach_us": approach, "contact_us": contact,
                  "sim_per_wall": summary["sim_seconds_per_wall_second"],
                  "docked_at": summary.get("time_to_dock_s"),
                  "peak_contact_N": summary.get("peak_contact_force_n")}))
"""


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
                f"  run {k + 1} {name:<6}: approach {r['approach_us']:6.1f} us, contact "
                f"{r['contact_us']:6.1f} us per tick, docking {r['sim_per_wall']:5.2f} sim s / "
                f"wall s",
                flush=True,
            )
    print(f"medians of {runs} runs each (after / before):")
    for key, unit in (
        ("approach_us", "us per tick, approach"),
        ("contact_us", "us per tick, contact"),
        ("sim_per_wall", "sim s / wall s, whole docking"),
    ):
        a, b = (float(np.median([r[key] for r in results[n]])) for n in ("before", "after"))
        print(f"  {unit:<30} before {a:7.2f}  after {b:7.2f}  ratio {b / a:.3f}")
    for name in trees:
        r = results[name][0]
        print(f"  {name:<6} docking: docked at {r['docked_at']} s, peak {r['peak_contact_N']} N")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", default="678bb25", help="the commit before the split")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--ticks", type=int, default=1000, help="ticks timed in contact")
    args = parser.parse_args()
    main(args.before, args.runs, args.ticks)
