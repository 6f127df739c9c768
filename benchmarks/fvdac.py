"""FVDAC numerics benchmark: accuracy and cost of control/fractional.py, and differint beside it.

Step problem (paper units N, mm, s): 5 D^1.2 x + 5 D^0.9 x + 8 x = 20 from rest, x_inf = 2.5,
at h = 5 ms. Reference: fixed-Talbot inversion of X(s) = 20 / (s (5 s^1.2 + 5 s^0.9 + 8)).

Prints
 (a) max |x - x_ref| / x_inf on [0, 10] s and on [590, 600] s (and at 1 h), 2 and 1 substeps;
 (b) the median cost of one 6-axis step (raw solver and the full AdmittanceController.step)
     after 1 s and after 1 h of simulated time: the 1 h state is really reached, by running
     all 720k ticks of the controller (about 15-20 s);
 (c) the same problem with differint 1.0.0 (`pip install differint==1.0.0`, the `bench`
     extra) used as a user would: its GL weights (differint.GLcoeffs) in an implicit
     Grunwald-Letnikov step over the full history each tick, and differint.GLpoint called
     on the full history each tick. Their cost grows with n; it is measured at a few
     horizons and extrapolated linearly to 1 h (labelled).

Run: .venv/bin/python benchmarks/fvdac.py [--hours 1.0]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from control import fractional as fr
from control.admittance import AdmittanceController, AdmittanceParams
from control.laplace import talbot

H = 0.005
M, K, KP, Q, BETA, GAMMA = 5.0, 5.0, 8.0, 20.0, 1.2, 0.9
X_INF = Q / KP


def reference(t):
    return talbot(lambda s: Q / (s * (M * s**BETA + K * s**GAMMA + KP)), t, n=24)


def max_error(t, x):
    return float(np.max(np.abs(x - reference(t))) / X_INF)


def solve(n, substeps=2):
    plan = fr.make_plan(M, KP, BETA, GAMMA, H, substeps)
    state = fr.initial_state(plan)
    kd, q = np.array([K]), np.array([Q])
    xs = np.empty(n + 1)
    xs[0] = 0.0
    for i in range(n):
        state = fr.fractional_step(plan, state, kd, q)
        xs[i + 1] = state.z[0, 0]
    return xs


def median_us(fn, n=3000):
    samples = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        fn()
        samples[i] = clock() - t0
    return float(np.median(samples)) / 1e3


def section_a():
    print("(a) accuracy, step problem at h = 5 ms, max |x - x_ref| / x_inf")
    n = 120_000
    t = np.arange(n + 1) * H
    for m in (2, 1):
        xs = solve(n, m)
        early = max_error(t[1:2001], xs[1:2001])
        late = max_error(t[118_000::10], xs[118_000::10])
        print(f"    substeps={m}:  [0, 10] s: {early:.2e}   [590, 600] s: {late:.2e}")


def section_b(hours):
    print("(b) cost of one 6-axis step [us, median of 3000], before/after the long run")
    params = AdmittanceParams.paper_defaults(damping="fixed")
    ctrl = AdmittanceController(params, H)
    wrench = np.array([0.0, 0.0, 20.0, 0.0, 0.0, 0.0])  # the step problem on Z (SI)
    plan = fr.make_plan(params.M_D, params.K_Pc, BETA, GAMMA, H)
    n_total = round(hours * 3600 / H)

    def costs():
        state = ctrl.state.law
        raw = median_us(lambda: fr.fractional_step(plan, state, params.K_Dc, wrench))
        saved = ctrl._state
        full = median_us(lambda: ctrl.step(wrench))
        ctrl._state = saved  # timing must not advance the run
        return raw, full

    for _ in range(200):
        ctrl.step(wrench)
    raw1, full1 = costs()
    t0 = time.perf_counter()
    xs = []
    for i in range(200, n_total):
        out = ctrl.step(wrench)
        if i >= n_total - 2000:
            xs.append(out.x_e[2] * 1000.0)  # [mm]
    wall = time.perf_counter() - t0
    raw2, full2 = costs()
    t_end = np.arange(n_total - 1999, n_total + 1) * H
    err = max_error(t_end[::10], np.array(xs)[::10])
    print(
        f"    after 1 s:     fractional_step {raw1:6.1f}   AdmittanceController.step {full1:6.1f}"
    )
    print(
        f"    after {hours:g} h:     fractional_step {raw2:6.1f}   "
        f"AdmittanceController.step {full2:6.1f}   "
        f"({n_total} ticks run in {wall:.1f} s wall, {wall / n_total * 1e6:.1f} us/tick)"
    )
    print(f"    ratio after/before: {raw2 / raw1:.3f} (raw), {full2 / full1:.3f} (controller)")
    print(f"    error over the last 10 s of the run (t ~ {n_total * H:.0f} s): {err:.2e}")


def gl_user_solver(n):
    """Implicit Grunwald-Letnikov over the full history with differint's weights."""
    import differint.differint as df

    wb, wg = df.GLcoeffs(BETA, n), df.GLcoeffs(GAMMA, n)
    cb, cg = M * H**-BETA, K * H**-GAMMA
    den = cb + cg + KP
    xs = np.zeros(n + 1)
    tick = np.empty(n)
    clock = time.perf_counter_ns
    for k in range(1, n + 1):
        t0 = clock()
        past = xs[k - 1 :: -1] if k > 1 else xs[:1]
        xs[k] = (Q - cb * np.dot(wb[1 : k + 1], past) - cg * np.dot(wg[1 : k + 1], past)) / den
        tick[k - 1] = clock() - t0
    return xs, tick


def section_c():
    print("(c) differint 1.0.0 on the same problem (as a user would use it)")
    try:
        import differint.differint as df
    except ImportError:
        print("    differint not installed: pip install differint==1.0.0 (the bench extra)")
        return
    n = 24_000  # 120 s
    xs, tick = gl_user_solver(n)
    t = np.arange(n + 1) * H
    early = max_error(t[1:2001], xs[1:2001])
    late = max_error(t[23_000::10], xs[23_000::10])
    c10 = float(np.median(tick[1900:2000])) / 1e3
    c120 = float(np.median(tick[-100:])) / 1e3
    slope = (c120 - c10) / (n - 2000)
    c1h = c10 + slope * (720_000 - 2000)
    print("    GLcoeffs + implicit GL, full history each tick (1 axis):")
    print(f"      error [0, 10] s: {early:.2e}   [110, 120] s: {late:.2e}")
    print(
        f"      cost per tick: {c10:.1f} us at 10 s, {c120:.1f} us at 120 s (measured); "
        f"~{c1h:.0f} us at 1 h (linear extrapolation; per axis)"
    )
    # GLpoint: one differint call per fractional term and tick, on the whole history
    hist = solve(20_000)
    costs = {}
    for npts in (2000, 20_000):
        vals = hist[:npts]
        span = (npts - 1) * H
        costs[npts] = median_us(lambda v=vals, s=span, p=npts: df.GLpoint(BETA, v, 0.0, s, p), 20)
    slope = (costs[20_000] - costs[2000]) / 18_000
    extrap = costs[2000] + slope * (720_000 - 2000)
    print("    GLpoint on the full history, per call (2 calls per axis and tick):")
    print(
        f"      {costs[2000]:.0f} us at 10 s, {costs[20_000]:.0f} us at 100 s (measured); "
        f"~{extrap / 1e3:.0f} ms at 1 h (linear extrapolation)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=1.0, help="simulated hours for (b)")
    args = parser.parse_args()
    section_a()
    section_b(args.hours)
    section_c()


if __name__ == "__main__":
    main()
