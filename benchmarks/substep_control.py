"""Median cost of the per-substep control path of app/loop.py, old vs new: the safety checks
of app/safety.py and ``ArsmcController.step`` of control/arsmc.py (issue 4: the three
together <= ~6 us per 1 ms substep).

Run: ``python benchmarks/substep_control.py [--calls 20000]``

"old" are the numpy implementations before the fast paths, kept here verbatim. Per substep
the loop runs, old: ``state_violation`` + ``gate_violation(zeros)`` + ARSMC + ``gate_violation``;
new: ``substep_violation(..., None, ...)`` + ARSMC + ``gate_violation``. Inputs cycle through
1000 in-limit random sets (the no-fault path the loop takes every substep). On 2 shared cores,
compare the ratios within one run rather than absolute numbers across runs.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from app.safety import (
    GateLimits,
    SafetyParams,
    gate_violation,
    state_violation,
    substep_violation,
)
from control.arsmc import ArsmcController, ArsmcParams, ArsmcState
from control.errors import ControlError
from robot.geometry import StewartGeometry


# -- the previous implementations -----------------------------------------------------------
def _old_vec6(a):
    if type(a) is not np.ndarray or a.dtype != np.float64:
        a = np.asarray(a, dtype=float)
    return a if a.shape == (6,) else None


def old_gate_violation(limits, u, l_d, ld_dot):
    u, l_d, ld_dot = _old_vec6(u), _old_vec6(l_d), _old_vec6(ld_dot)
    if u is None or l_d is None or ld_dot is None:
        return "gate_non_finite"
    if not math.isfinite(u.sum() + l_d.sum() + ld_dot.sum()):
        return "gate_non_finite"
    if (l_d < limits.length_min).any() or (l_d > limits.length_max).any():
        return "gate_stroke"
    if abs(ld_dot).max() > limits.max_speed:
        return "gate_speed"
    if abs(u).max() > limits.max_force:
        return "gate_force"
    return None


def old_state_violation(limits, x, x_dot):
    x, x_dot = _old_vec6(x), _old_vec6(x_dot)
    if x is None or x_dot is None or not math.isfinite(x.sum() + x_dot.sum()):
        return "state_non_finite"
    if (x < limits.length_min).any() or (x > limits.length_max).any():
        return "leg_end_stop"
    if abs(x_dot).max() > limits.max_speed:
        return "leg_overspeed"
    return None


def old_arsmc_step(params, state, x, x_dot, x_d, x_d_dot, x_d_ddot, u_ff, dt):
    if not dt > 0.0 or not math.isfinite(dt):
        raise ControlError(f"dt must be finite and > 0 [s], got {dt!r}")
    p = params
    m_hat = state.m_hat
    try:
        e_dot = np.subtract(x_d_dot, x_dot)
        s = e_dot + p.c * np.subtract(x_d, x)
        w = x_d_ddot + p.c * e_dot
        u = m_hat * w + p.k * s + p.eta * np.tanh(0.5 * p.a * s) + u_ff
    except ValueError as exc:
        raise ControlError(f"ARSMC inputs must have shape {m_hat.shape}: {exc}") from None
    if u.shape != m_hat.shape:
        raise ControlError(f"inputs must have shape {m_hat.shape}, got {u.shape}")
    if not math.isfinite(u @ u):
        raise ControlError("non-finite ARSMC input")
    m_hat = np.minimum(np.maximum(m_hat + (p.upsilon * dt) * (s * w), p.m_min), p.m_max)
    return u, ArsmcState(m_hat), s


class OldArsmcController(ArsmcController):
    def step(self, x, x_dot, x_d, x_d_dot, x_d_ddot, u_ff, dt):
        u, self.state, self.s = old_arsmc_step(
            self.params, self.state, x, x_dot, x_d, x_d_dot, x_d_ddot, u_ff, dt
        )
        return u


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
    old_ctl, new_ctl = OldArsmcController(params), ArsmcController(params)
    force = [np.full(6, 400.0) + s[0] for s in sets]

    def gate(fn):
        return lambda k: fn(lim, force[k % n], sets[k % n][2], sets[k % n][3])

    def state(fn):
        return lambda k: fn(lim, sets[k % n][0], sets[k % n][1])

    def old_pre(k):
        x, x_dot, l_d, ld_dot = sets[k % n][:4]
        return old_state_violation(lim, x, x_dot) or old_gate_violation(lim, zero, l_d, ld_dot)

    def new_pre(k):
        x, x_dot, l_d, ld_dot = sets[k % n][:4]
        return substep_violation(lim, x, x_dot, None, l_d, ld_dot)

    def new_fused_u(k):
        x, x_dot, l_d, ld_dot = sets[k % n][:4]
        return substep_violation(lim, x, x_dot, force[k % n], l_d, ld_dot)

    def arsmc(ctl):
        return lambda k: ctl.step(*sets[k % n], h)

    def substep(pre, ctl, post):
        def run(k):
            x, x_dot, l_d, ld_dot, a_d, grav = sets[k % n]
            if pre(k) is None:
                u = ctl.step(x, x_dot, l_d, ld_dot, a_d, grav, h)
                return post(lim, u, l_d, ld_dot)
            return None

        return run

    rows = [
        ("gate_violation", gate(old_gate_violation), gate(gate_violation)),
        ("state_violation", state(old_state_violation), state(state_violation)),
        ("pre-controller check (state or gate(0))", old_pre, new_pre),
        ("substep_violation with u (new only)", None, new_fused_u),
        ("ArsmcController.step", arsmc(old_ctl), arsmc(new_ctl)),
        (
            "substep: checks + ARSMC + gate",
            substep(old_pre, OldArsmcController(params), old_gate_violation),
            substep(new_pre, ArsmcController(params), gate_violation),
        ),
    ]
    print(f"median per call [us], {calls} calls each")
    print(f"{'':42s} {'old':>8s} {'new':>8s} {'old/new':>8s}")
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
