"""Shared by the A/B benchmarks: time cases interleaved and print medians, minimums and B/A.

Not a benchmark itself (``stewart-dock bench`` lists no name starting with ``_``).
"""

from __future__ import annotations

import timeit
from collections.abc import Callable

import numpy as np


def report(cases: dict[str, Callable[[], object]], n: int, rounds: int) -> None:
    """Each round times ``n`` calls of every case in turn (``timeit.repeat``), so that all see
    the same minutes of a shared machine; prints the median and minimum per call [us] over the
    rounds, and the first two cases' ratio B/A."""
    times: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(rounds):  # interleaved: A, B, ... in every round
        for name, fn in cases.items():
            times[name] += timeit.repeat(fn, number=n, repeat=1)
    print(f"per call [us], {rounds} rounds x {n} calls: median  min")
    stats = {}
    for name, t in times.items():
        per = np.array(t) / n * 1e6
        stats[name] = (float(np.median(per)), float(per.min()))
        print(f"  {name:54s} {stats[name][0]:6.2f} {stats[name][1]:6.2f}")
    (a_med, a_min), (b_med, b_min) = list(stats.values())[:2]
    print(
        f"  B / A: median {b_med / a_med:.2f} (A/B {a_med / b_med:.2f}x), min {b_min / a_min:.2f}"
    )
