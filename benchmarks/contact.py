"""Median cost of one pin/hole/face contact evaluation (robot.contact), per scene state.

Run: python benchmarks/contact.py [--n 5000]
The plant calls the contact once per 1 ms substep with ``check=False``. Per state it prints the
median / p99 per call of the numpy reference (``_evaluate_numpy``, the implementation before the
compiled kernel), of the compiled kernel (``evaluate(..., check=False)``) and of the checked
path (``evaluate(...)``, validation + kernel), same inputs, same run; inputs are read-only
arrays, as the plant hands them out. Targets: kernel <= ~3 us in approach, <= ~6 us in contact.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from robot.contact import ContactModel, _evaluate_numpy
from robot.segments import rotation_zyx

STATES = {
    # name: (x, y, z, rx, ry, rz) of the movable face relative to the fixed face
    "approach (no contact)": (3e-3, -0.05, -3e-3, 0.004, -0.003, 0.002),
    "lead-in chamfers": (3e-3, -0.024, -2e-3, 0.004, -0.003, 0.002),
    "pins on hole walls": (0.05e-3, -0.01, 0.0, 0.003, 0.0, 0.002),
    "faces seated": (0.0, 1e-4, 0.0, 0.0005, 0.0, 0.0),
}


def _read_only(*arrays):
    out = []
    for a in arrays:
        a = np.array(a, dtype=float)
        a.flags.writeable = False
        out.append(a)
    return out


def _times(fn, n: int) -> np.ndarray:
    for _ in range(200):  # warm-up
        fn()
    times = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        fn()
        times[i] = time.perf_counter_ns() - t0
    return times / 1e3


def main(n: int = 5000) -> None:
    model = ContactModel()
    pf, Rf = _read_only([0.0, 1.2, 0.9], np.eye(3))
    v, w = _read_only([1e-3, 5e-3, -1e-3], [1e-3, 0.0, 2e-3])
    t0 = time.perf_counter()
    model.evaluate(pf, Rf, v, w, pf, Rf)
    first = time.perf_counter() - t0
    print(f"first call (compile, or load from numba's cache): {first:.2f} s")
    print(f"contact evaluation, {n} calls per state: median / p99 per call [us]")
    print(
        f"  {'state':24s} {'numpy reference':>17s} {'kernel':>17s} {'checked kernel':>17s}  |F| [N]"
    )
    for name, pose in STATES.items():
        p, R = _read_only(pf + np.array(pose[:3]), rotation_zyx(*pose[3:]))
        args = (p, R, v, w, pf, Rf)
        calls = (  # arguments bound as locals, as in the plant loop
            lambda m=model, p=p, R=R: _evaluate_numpy(m, p, R, v, w, pf, Rf),
            lambda m=model, p=p, R=R: m.evaluate(p, R, v, w, pf, Rf, check=False),
            lambda m=model, p=p, R=R: m.evaluate(p, R, v, w, pf, Rf),
        )
        cols = []
        for fn in calls:
            t = _times(fn, n)
            cols.append(f"{np.median(t):7.1f} / {np.percentile(t, 99):7.1f}")
        force = math.hypot(*model.evaluate(*args, check=False).force)
        print(f"  {name:24s} {cols[0]:>17s} {cols[1]:>17s} {cols[2]:>17s}  {force:7.2f}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n", type=int, default=5000)
    main(parser.parse_args().n)
