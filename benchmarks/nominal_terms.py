"""Cost of one uncached ``NominalModel._evaluate`` (the controllers' leg-space inertia and
gravity at a new pose): the Pinocchio-Jacobian path it had against the analytic-Jacobian kernel
(robot/closed_chain_kernel.py ``leg_space_terms``) it has now.

Run: python benchmarks/nominal_terms.py [--n 2000] [--rounds 25]

(A) the previous ``_evaluate``: configuration, ``pin.computeJointJacobians`` + ``pin.crba`` +
``pin.computeGeneralizedGravity``, the six ``constraint.calc``, ``pin.getConstraintsJacobian``
and ``ChainModel.leg_space_terms`` (the compiled 18 x 18 solve for S and its products).
(B) the current one: configuration, ``crba`` + ``computeGeneralizedGravity`` and the compiled
``leg_space_terms(q, M, g, consts, ...)``. Both with ``_check_pose`` and the LegDynamics
wrapping, the one-entry cache defeated by clearing ``_key`` before every call. Interleaved:
each round times ``n`` calls of every case with ``timeit.repeat``; prints the median and minimum
per call over the rounds, and B/A. The machine is shared: trust the medians and minimums.
"""

from __future__ import annotations

import argparse
import timeit

import numpy as np
import pinocchio as pin

from robot.closed_chain_kernel import leg_space_terms
from robot.geometry import StewartGeometry
from robot.nominal import LegDynamics, NominalModel, _check_pose


class PinocchioJacobianNominal(NominalModel):
    """NominalModel with the previous ``_evaluate`` (Pinocchio's loop Jacobian)."""

    def __init__(self, geometry: StewartGeometry):
        super().__init__(geometry)
        self._constraints = tuple(zip(self._chain.cms, self._chain.cds, strict=True))

    def _evaluate(self, p: np.ndarray, R: np.ndarray):
        values = p.tolist() + R.ravel().tolist()
        key = self._key
        if key is not None:
            tol = self.cache_tolerance
            if all(abs(a - b) <= tol for a, b in zip(values, key, strict=True)):
                return self._cached
        _check_pose(p, R)
        c = self._chain
        q = c.configuration(p, R)
        model, data = c.model, c.data
        pin.computeJointJacobians(model, data, q)
        pin.crba(model, data, q)
        g = pin.computeGeneralizedGravity(model, data, q)
        for constraint, constraint_data in self._constraints:
            constraint.calc(model, data, constraint_data)
        jc = pin.getConstraintsJacobian(model, data, c.cms, c.cds)
        S, inertia, gravity = c.leg_space_terms(jc, data.M, g)
        dyn = LegDynamics(inertia=inertia, gravity_forces=gravity)
        dyn.inertia.flags.writeable = False
        dyn.gravity_forces.flags.writeable = False
        self._key, self._cached = values, (q, S, dyn)
        return self._cached


def main(n: int, rounds: int) -> None:
    geometry = StewartGeometry()
    old, new = PinocchioJacobianNominal(geometry), NominalModel(geometry)
    p = geometry.home_position + np.array([0.003, -0.002, 0.004])
    R = pin.rpy.rpyToMatrix(0.01, -0.02, 0.015)

    def eval_a():
        old._key = None
        return old._evaluate(p, R)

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
        "A  _evaluate, Pinocchio loop Jacobian + 18x18 solve": eval_a,
        "B  _evaluate, analytic loop Jacobian kernel": eval_b,
        "   (B: crba + computeGeneralizedGravity only)": pin_only,
        "   (B: leg_space_terms kernel only)": kernel_only,
    }
    times = {name: [] for name in cases}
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


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n", type=int, default=2000)
    parser.add_argument("--rounds", type=int, default=25)
    args = parser.parse_args()
    main(args.n, args.rounds)
