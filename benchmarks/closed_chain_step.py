"""Cost of one closed-chain 1 ms step: Pinocchio's constraintDynamics path against crba +
nonLinearEffects + the compiled kernel (robot/closed_chain_kernel.py).

Run: python benchmarks/closed_chain_step.py [--n 2000] [--rounds 25]

(A) what ``StewartPlant._integrate`` does, plus the copy of ``data.lambda_c`` the plant keeps:
``pin.constraintDynamics`` + ``advance_velocity`` + ``pin.integrate`` + the finiteness check.
(B) ``pin.crba`` + ``pin.nonLinearEffects`` + ``closed_chain_step`` (fresh output arrays, as a
state keeps them). Same state (a pose near home, a consistent twist, leg forces around the
gravity hold; q and v read-only, as the plant hands them out), interleaved: each round times
``n`` calls of A then ``n`` of B with ``timeit.repeat``; prints the median and minimum per call
over the rounds, and B/A. The machine is shared: trust the medians and minimums, not one run.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
from numba import njit

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _interleaved import report

from robot.closed_chain_kernel import closed_chain_constants, closed_chain_step
from robot.nominal import NominalModel
from robot.plant import StewartPlant


# path A's two kernels, as robot/plant_kernel.py had them before the compiled closed-chain step
@njit(cache=True)
def all_finite(a: np.ndarray, b: np.ndarray) -> bool:
    """No NaN or infinity in ``a`` or ``b``."""
    for x in a:
        if not math.isfinite(x):
            return False
    for x in b:
        if not math.isfinite(x):
            return False
    return True


@njit(cache=True)
def advance_velocity(v: np.ndarray, ddq: np.ndarray, dt: float, v_new: np.ndarray,
                     dq: np.ndarray) -> bool:  # fmt: skip
    """Explicit (semi-implicit Euler) velocity update of a step: ``v_new = v + ddq dt`` and the
    configuration increment ``dq = v_new dt`` (the same operations as the NumPy expressions);
    False if v_new is not finite."""
    finite = True
    for i in range(v.shape[0]):
        vi = v[i] + ddq[i] * dt
        v_new[i] = vi
        dq[i] = vi * dt
        if not math.isfinite(vi):
            finite = False
    return finite


def _state(plant: StewartPlant):
    """(q, v, tau): a pose near home with a twist, leg forces around the gravity hold."""
    g = plant.geometry
    p = g.home_position + np.array([0.003, -0.002, 0.004])
    R = pin.rpy.rpyToMatrix(0.01, -0.02, 0.015)
    plant.reset(p, R, [0.02, -0.01, 0.03], [0.05, 0.1, -0.04])
    st = plant.snapshot()
    tau = np.zeros(plant.chain.model.nv)
    hold = NominalModel(g).gravity_leg_forces(*plant.platform_pose())
    tau[plant.chain.idx.prismatic_v] = hold + np.array([300.0, -200.0, 150.0, 0.0, -100.0, 50.0])
    return st.q, st.v, tau


def main(n: int, rounds: int) -> None:
    plant = StewartPlant()
    chain, dt = plant.chain, plant.dt
    model, data, cms, cds = chain.model, chain.data, chain.cms, chain.cds
    prox = pin.ProximalSettings(1e-12, 0.0, 1)
    nq, nv = model.nq, model.nv
    (consts,) = closed_chain_constants(chain)
    data_b = model.createData()
    q, v, tau = _state(plant)

    def step_a():
        ddq = pin.constraintDynamics(model, data, q, v, tau, cms, cds, prox)
        v_new, dq = np.empty(nv), np.empty(nv)
        finite = advance_velocity(v, ddq, dt, v_new, dq)
        q_new = pin.integrate(model, q, dq)
        if not (finite and all_finite(q_new, q_new)):
            raise RuntimeError("A: non-finite")
        return q_new, v_new, ddq, data.lambda_c.copy()

    def step_b():
        M = pin.crba(model, data_b, q)
        nle = pin.nonLinearEffects(model, data_b, q, v)
        q_new, v_new, ddq, lam = np.empty(nq), np.empty(nv), np.empty(nv), np.empty(18)
        if not closed_chain_step(q, v, tau, M, nle, consts, dt, q_new, v_new, ddq, lam):
            raise RuntimeError("B: not finite or not positive definite")
        return q_new, v_new, ddq, lam

    M = pin.crba(model, data_b, q)
    nle = pin.nonLinearEffects(model, data_b, q, v)
    outs = np.empty(nq), np.empty(nv), np.empty(nv), np.empty(18)

    def pin_only():
        pin.crba(model, data_b, q)
        pin.nonLinearEffects(model, data_b, q, v)

    def kernel_only():
        closed_chain_step(q, v, tau, M, nle, consts, dt, *outs)

    a, b = step_a(), step_b()  # compile / load, and check they agree
    names = ("q_new", "v_new", "ddq", "lambda")
    for name, x, y in zip(names, a, b, strict=True):
        print(f"  {name:7s} |B - A| / |A| = {np.linalg.norm(x - y) / np.linalg.norm(x):.1e}")
    cases = {
        "A  constraintDynamics + advance_velocity + integrate": step_a,
        "B  crba + nonLinearEffects + closed_chain_step": step_b,
        "   (B: crba + nonLinearEffects only)": pin_only,
        "   (B: closed_chain_step only)": kernel_only,
    }
    report(cases, n, rounds)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n", type=int, default=2000)
    parser.add_argument("--rounds", type=int, default=25)
    args = parser.parse_args()
    main(args.n, args.rounds)
