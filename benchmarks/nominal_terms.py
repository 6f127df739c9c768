"""Cost of one uncached ``NominalModel._evaluate`` (the controllers' leg-space inertia and
gravity at a new pose): the Pinocchio-Jacobian path it had against the analytic-Jacobian kernel
(robot/closed_chain_kernel.py ``leg_space_terms``) it has now.

Run: python benchmarks/nominal_terms.py [--n 2000] [--rounds 25]

(A) the Pinocchio-Jacobian path, as ``_evaluate`` had it: configuration, ``pin.crba`` +
``pin.computeGeneralizedGravity``, ``ChainModel.constraint_jacobian`` (joint Jacobians, the six
``constraint.calc``, ``pin.getConstraintsJacobian``), S by a LAPACK solve of Jc S = 0 and the
products in numpy (before this benchmark was written the solve and products were compiled too:
~27 us median then, against ~16 us for B). (B) the current ``_evaluate``: configuration,
``crba`` + ``computeGeneralizedGravity`` and the compiled ``leg_space_terms(q, M, g, consts,
...)``, the one-entry cache defeated by clearing ``_key`` before every call. Both check the
pose. Interleaved:
each round times ``n`` calls of every case with ``timeit.repeat``; prints the median and minimum
per call over the rounds, and B/A. The machine is shared: trust the medians and minimums.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _interleaved import report

from robot.closed_chain_kernel import leg_space_terms
from robot.geometry import StewartGeometry
from robot.nominal import LegDynamics, NominalModel, _check_pose


def pinocchio_jacobian_terms(chain, p: np.ndarray, R: np.ndarray):
    """(q, S, LegDynamics) of the pose by Pinocchio's loop Jacobian: the same configuration and
    pose check as ``_evaluate``, then ``computeJointJacobians``, ``crba``, gravity, the six
    ``constraint.calc`` and ``getConstraintsJacobian``, S by a LAPACK solve of Jc S = 0
    (``ChainModel.basis_from_jacobian``) and the products in numpy."""
    _check_pose(p, R)
    q = chain.configuration(p, R)
    model, data = chain.model, chain.data
    M = pin.crba(model, data, q)
    g = pin.computeGeneralizedGravity(model, data, q)
    S = chain.basis_from_jacobian(chain.constraint_jacobian(q))
    M_full = np.triu(M) + np.triu(M, 1).T
    return q, S, LegDynamics(inertia=S.T @ M_full @ S, gravity_forces=S.T @ g)


def main(n: int, rounds: int) -> None:
    geometry = StewartGeometry()
    new = NominalModel(geometry)
    reference_chain = NominalModel(geometry).chain
    p = geometry.home_position + np.array([0.003, -0.002, 0.004])
    R = pin.rpy.rpyToMatrix(0.01, -0.02, 0.015)

    def eval_a():
        return pinocchio_jacobian_terms(reference_chain, p, R)

    def eval_b():
        new._key = None
        return new._evaluate(p, R)

    c = new.chain
    q = c.configuration(p, R)
    model, data = c.model, c.model.createData()
    M = pin.crba(model, data, q)
    g = pin.computeGeneralizedGravity(model, data, q)
    outs = np.empty((24, 6)), np.empty((6, 6)), np.empty(6)
    consts = new._consts

    def pin_only():
        pin.crba(model, data, q)
        pin.computeGeneralizedGravity(model, data, q)

    def kernel_only():
        leg_space_terms(q, M, g, consts, *outs)

    (qa, Sa, da), (qb, Sb, db) = eval_a(), eval_b()  # warm, and check they agree
    for name, x, y in (
        ("q", qa, qb),
        ("S", Sa, Sb),
        ("inertia", da.inertia, db.inertia),
        ("gravity", da.gravity_forces, db.gravity_forces),
    ):
        print(f"  {name:8s} |B - A| / |A| = {np.linalg.norm(x - y) / np.linalg.norm(x):.1e}")
    kernel_only()
    cases = {
        "A  Pinocchio loop Jacobian, LAPACK solve, numpy products": eval_a,
        "B  _evaluate, analytic loop Jacobian kernel": eval_b,
        "   (B: crba + computeGeneralizedGravity only)": pin_only,
        "   (B: leg_space_terms kernel only)": kernel_only,
    }
    report(cases, n, rounds)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n", type=int, default=2000)
    parser.add_argument("--rounds", type=int, default=25)
    args = parser.parse_args()
    main(args.n, args.rounds)
