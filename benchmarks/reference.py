"""Cost of the per-tick reference kinematics: ``leg_reference`` and ``check_pose``, the numpy
reference path against the compiled one (robot/kinematics_kernel.py), in the same run.

Run: ``python benchmarks/reference.py [--poses 200] [--repeats 15]``; for the cold numba
compile time, point numba at an empty cache: ``NUMBA_CACHE_DIR=$(mktemp -d) python ...``.

Each call gets a new pose (``--poses`` seeded reachable poses with random rates, cycled), as a
tick does, so no per-pose cache hits; "tick" is ``leg_reference`` then ``check_pose`` of its
platform pose with a margin, as ``DockingLoop._reference`` calls them. Prints the median and
the min over ``--repeats`` batches of the mean cost of one call [us]. The machine is shared:
compare the old/new ratio within one run.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import timeit
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

_T0 = time.perf_counter()
import numpy as np  # noqa: E402

from app.upper.reference import leg_reference, leg_reference_numpy  # noqa: E402
from robot.geometry import StewartGeometry  # noqa: E402
from robot.kinematics import pose_to_matrix  # noqa: E402
from robot.reachability import check_pose, check_pose_numpy, sample_reachable  # noqa: E402

IMPORT_S = time.perf_counter() - _T0
MARGIN = 0.05


def first_calls(g: StewartGeometry) -> tuple[float, float]:
    """Wall time [s] of the first leg_reference and the first check_pose of this process
    (numba compiles, or loads from its cache, on first use)."""
    face = np.r_[g.home_position + g.face_in_platform, 0.0, 0.0, 0.0]
    zero = np.zeros(6)
    t0 = time.perf_counter()
    ref = leg_reference(g, face, zero, zero, zero, zero, zero)
    t1 = time.perf_counter()
    check_pose(g, ref.p, ref.R, MARGIN)
    return t1 - t0, time.perf_counter() - t1


def inputs(g: StewartGeometry, count: int):
    """``count`` seeded (face_d, face_d', face_d'', x_e, x_e', x_e'') of reachable poses."""
    rng = np.random.default_rng(0)
    out = []
    for pose6 in sample_reachable(g, rng, count, margin=0.1):
        p, R = pose_to_matrix(pose6)
        face = np.r_[p + R @ g.face_in_platform, pose6[3:]]
        rates = np.r_[rng.normal(scale=0.01, size=3), rng.normal(scale=0.02, size=3)]
        acc = np.r_[rng.normal(scale=0.05, size=3), rng.normal(scale=0.1, size=3)]
        x_e = np.r_[rng.normal(scale=2e-3, size=3), rng.normal(scale=0.01, size=3)]
        out.append((face, rates, acc, x_e, rng.normal(scale=0.01, size=6), np.zeros(6)))
    return out


def per_call_us(fn, args_list, repeats: int) -> tuple[float, float]:
    """(median, min) over ``repeats`` batches (one pass over ``args_list``) [us per call]."""

    def batch():
        for args in args_list:
            fn(*args)

    batch()  # warm-up
    times = timeit.repeat(batch, number=1, repeat=repeats)
    n = len(args_list)
    return statistics.median(times) / n * 1e6, min(times) / n * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=15)
    opts = parser.parse_args()
    g = StewartGeometry()
    lr_first, cp_first = first_calls(g)
    print(f"import (numpy, numba, app.upper.reference, robot.reachability): {IMPORT_S:.2f} s")
    print(f"first call: leg_reference {lr_first:.2f} s, check_pose {cp_first:.2f} s")
    args = inputs(g, opts.poses)
    refs = [leg_reference_numpy(g, *a) for a in args]
    poses = [(g, r.p, r.R, MARGIN) for r in refs]

    def tick(lr, cp):
        def run(*a):
            ref = lr(g, *a)
            return cp(g, ref.p, ref.R, MARGIN)

        return run

    rows = [
        ("leg_reference", leg_reference_numpy, leg_reference, [(g, *a) for a in args]),
        ("check_pose (new pose)", check_pose_numpy, check_pose, poses),
        (
            "tick: both",
            tick(leg_reference_numpy, check_pose_numpy),
            tick(leg_reference, check_pose),
            args,
        ),
    ]
    print(f"\ncost per call [us], {opts.poses} poses x {opts.repeats} batches")
    print(
        f"  {'':24s} {'old median':>10s} {'new median':>10s} {'old min':>8s} {'new min':>8s}"
        f" {'ratio':>6s}"
    )
    for name, old, new, calls in rows:
        old_med, old_min = per_call_us(old, calls, opts.repeats)
        new_med, new_min = per_call_us(new, calls, opts.repeats)
        print(
            f"  {name:24s} {old_med:10.1f} {new_med:10.1f} {old_min:8.1f} {new_min:8.1f}"
            f" {old_med / new_med:6.1f}"
        )


if __name__ == "__main__":
    main()
