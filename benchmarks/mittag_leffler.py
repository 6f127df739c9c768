"""Median wall time of one vectorised Mittag-Leffler call on 1000 points.

python benchmarks/mittag_leffler.py
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from control.closed_form import step_response
from control.mittag_leffler import mittag_leffler

REPEATS = 30


def _median_ms(fn) -> float:
    fn()  # warm-up
    times = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def main() -> None:
    z_wide = np.linspace(-1000.0, 5.0, 1000)
    z_small = np.linspace(-1.0, 1.0, 1000)
    print(f"mittag_leffler, 1000 points, median of {REPEATS} calls")
    for alpha, beta in [(0.1, 1.0), (0.3, 1.2), (0.5, 1.0), (0.9, 2.0), (1.2, 2.2), (1.8, 3.0)]:
        wide = _median_ms(lambda a=alpha, b=beta: mittag_leffler(z_wide, a, b))
        small = _median_ms(lambda a=alpha, b=beta: mittag_leffler(z_small, a, b))
        print(
            f"  alpha={alpha:<4} beta={beta:<4} z in [-1000, 5]: {wide:6.2f} ms"
            f"   z in [-1, 1]: {small:6.2f} ms"
        )
    t = np.linspace(0.0, 10.0, 1000)
    ms = _median_ms(lambda: step_response(t, 5e3, 5e3, 20.0, 1.2, 0.9))
    print(f"step_response (paper law p=1.2, q=0.9), 1000 times: {ms:6.2f} ms")


if __name__ == "__main__":
    main()
