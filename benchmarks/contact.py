"""Median cost of one pin/hole/face contact evaluation (robot.contact), per scene state.

Run: python benchmarks/contact.py [--n 5000]
The plant calls the contact once per 1 ms substep; the target is a median below 100 us.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from robot.contact import ContactModel
from robot.segments import rotation_zyx

STATES = {
    # name: (x, y, z, rx, ry, rz) of the movable face relative to the fixed face
    "approach (no contact)": (3e-3, -0.05, -3e-3, 0.004, -0.003, 0.002),
    "lead-in chamfers": (3e-3, -0.024, -2e-3, 0.004, -0.003, 0.002),
    "pins on hole walls": (0.05e-3, -0.01, 0.0, 0.003, 0.0, 0.002),
    "faces seated": (0.0, 1e-4, 0.0, 0.0005, 0.0, 0.0),
}


def main(n: int = 5000) -> None:
    model = ContactModel()
    pf, Rf = np.array([0.0, 1.2, 0.9]), np.eye(3)
    v, w = np.array([1e-3, 5e-3, -1e-3]), np.array([1e-3, 0.0, 2e-3])
    print(f"contact evaluation, {n} calls per state (median / p99 per call)")
    for name, pose in STATES.items():
        p, R = pf + np.array(pose[:3]), rotation_zyx(*pose[3:])
        for _ in range(200):  # warm-up
            model.evaluate(p, R, v, w, pf, Rf)
        times = np.empty(n)
        for i in range(n):
            t0 = time.perf_counter_ns()
            r = model.evaluate(p, R, v, w, pf, Rf)
            times[i] = time.perf_counter_ns() - t0
        med, p99 = np.median(times) / 1e3, np.percentile(times, 99) / 1e3
        print(
            f"  {name:24s} median {med:6.1f} us   p99 {p99:6.1f} us   "
            f"|F| {math.hypot(*r.force):7.2f} N"
        )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n", type=int, default=5000)
    main(parser.parse_args().n)
