"""Median cost of the per-substep control path of app/upper/loop.py: the safety checks of
app/lower/safety.py, plain against compiled-first, and ``ArsmcController.step`` of control/arsmc.py.

Run: ``python benchmarks/substep_control.py [--calls 20000]``

"plain" are app/lower/safety.py's general numpy definitions (``_gate_violation``,
``_state_violation``: what every check was before the compiled all-inside test, and what
still names a fault). Per substep the loop runs ``substep_violation(..., None, ...)`` + ARSMC
+ ``gate_violation``; plain: ``state`` + ``gate(zeros)`` + ARSMC + ``gate``. Inputs cycle
through 1000 in-limit random sets (the no-fault path the loop takes every substep). On 2
shared cores, compare the ratios within one run rather than absolute numbers across runs.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from app.lower.safety import (
    GateLimits,
    SafetyParams,
    _gate_violation,
    _state_violation,
    gate_violation,
    state_violation,
    substep_violation,
)
from control.arsmc import ArsmcController, ArsmcParams
from robot.geometry import StewartGeometry


# -- timing ---------------------------------------------------------------------------------
def _median_us(fn, calls: int, batch: int = 50) -> float:
    """Median over batches of the mean time per call [us]."""
    for k in range(min(calls, 2000)):
        fn(k)
    clock = time.perf_counter_ns
    samples = []
    for start in range(0, calls, batch):
        t0 = clock()
        for k in range(start, start + batch):
            fn(k)
        samples.append((clock() - t0) / batch)
    return statistics.median(samples) / 1e3


def _inputs(geometry: StewartGeometry, n: int = 1000):
    rng = np.random.default_rng(0)
    home = np.asarray(geometry.home_leg_lengths, dtype=float)
    sets = []
    for _ in range(n):
        x = home + rng.normal(scale=1e-3, size=6)
        x_dot = rng.normal(scale=1e-2, size=6)
        l_d = x + rng.normal(scale=1e-4, size=6)
        ld_dot = x_dot + rng.normal(scale=1e-3, size=6)
        a_d = rng.normal(scale=1e-1, size=6)
        grav = 400.0 + rng.normal(scale=10.0, size=6)
        sets.append((x, x_dot, l_d, ld_dot, a_d, grav))
    return sets


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20000)
    calls = ap.parse_args().calls
    geometry = StewartGeometry()
    lim = GateLimits.for_geometry(geometry, SafetyParams())
    sets = _inputs(geometry)
    n = len(sets)
    zero = np.zeros(6)
    h = 0.001
    params = ArsmcParams.paper_defaults()
    ctl = ArsmcController(params)
    force = [np.full(6, 400.0) + s[0] for s in sets]

    def gate(fn):
        return lambda k: fn(lim, force[k % n], sets[k % n][2], sets[k % n][3])

    def state(fn):
        return lambda k: fn(lim, sets[k % n][0], sets[k % n][1])

    def old_pre(k):
        x, x_dot, l_d, ld_dot = sets[k % n][:4]
        return _state_violation(lim, x, x_dot) or _gate_violation(lim, zero, l_d, ld_dot)

    def new_pre(k):
        x, x_dot, l_d, ld_dot = sets[k % n][:4]
        return substep_violation(lim, x, x_dot, None, l_d, ld_dot)

    def new_fused_u(k):
        x, x_dot, l_d, ld_dot = sets[k % n][:4]
        return substep_violation(lim, x, x_dot, force[k % n], l_d, ld_dot)

    def substep(pre, ctl, post):
        def run(k):
            x, x_dot, l_d, ld_dot, a_d, grav = sets[k % n]
            if pre(k) is None:
                u = ctl.step(x, x_dot, l_d, ld_dot, a_d, grav, h)
                return post(lim, u, l_d, ld_dot)
            return None

        return run

    rows = [
        ("gate_violation", gate(_gate_violation), gate(gate_violation)),
        ("state_violation", state(_state_violation), state(state_violation)),
        ("pre-controller check (state or gate(0))", old_pre, new_pre),
        ("substep_violation with u", None, new_fused_u),
        ("ArsmcController.step", None, lambda k: ctl.step(*sets[k % n], h)),
        (
            "substep: checks + ARSMC + gate",
            substep(old_pre, ArsmcController(params), _gate_violation),
            substep(new_pre, ArsmcController(params), gate_violation),
        ),
    ]
    print(f"median per call [us], {calls} calls each")
    print(f"{'':42s} {'plain':>8s} {'new':>8s} {'ratio':>8s}")
    for name, old, new in rows:
        t_new = _median_us(new, calls)
        if old is None:
            print(f"{name:42s} {'':>8s} {t_new:8.2f}")
            continue
        t_old = _median_us(old, calls)
        print(f"{name:42s} {t_old:8.2f} {t_new:8.2f} {t_old / t_new:8.1f}")
    bad = np.full(6, np.nan)
    t_fault = _median_us(lambda k: gate_violation(lim, bad, sets[k % n][2], zero), calls // 4)
    print(f"{'gate_violation on a fault (general path)':42s} {'':>8s} {t_fault:8.2f}")


if __name__ == "__main__":
    main()
