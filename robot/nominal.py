"""What a controller may know of the plant: the nominal closed-chain dynamics in leg space.

With S(q) (24 x 6) the velocity null space of the six loops parameterised by the leg rates
(all joint velocities = S ldot, see :meth:`robot.pin_model.ChainModel.leg_space_basis`), the
closed chain obeys, in leg space,

    Lambda(q) ldd + h(q, ldot) = f,    Lambda = S^T M S,    h = S^T (C v + M Sdot ldot + g),

with f the six leg forces [N] (positive extends). This module gives, for the nominal payload
and no friction (what both controllers are told, DESIGN.md section 5):

- :meth:`NominalModel.gravity_leg_forces` = S^T g(q): the leg forces that hold the platform
  statically at a pose, leg masses included;
- :meth:`NominalModel.leg_inertia` = Lambda [kg];
- :meth:`NominalModel.bias_leg_forces` = S^T (C v + M Sdot ldot) [N], velocity terms only,
  computed exactly as ``-Lambda ldd0 - S^T g`` with ldd0 the leg accelerations of the
  constrained model under zero leg force.

Cost (this shared 2-core machine, benchmarks/nominal_terms.py): gravity + inertia together
~12 us (minimum; median ~16 us) per new pose (the compiled IK configuration; Pinocchio's
``crba`` and gravity; S and its products from the loops' analytic Jacobians,
:func:`robot.closed_chain_kernel.leg_space_terms`), against ~27 us (median) with Pinocchio's
loop Jacobian and the compiled 18 x 18 solve it replaced (~46 us with the numpy solve the
tests compare with); a repeated call at the same pose hits a
one-entry cache (exact match, or within ``cache_tolerance`` [m, and rotation-matrix entries]
if set), ~2 us; ``bias_leg_forces`` ~85 us.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from robot.closed_chain_kernel import closed_chain_constants
from robot.closed_chain_kernel import leg_space_terms as _leg_space_terms
from robot.errors import RobotError
from robot.geometry import StewartGeometry
from robot.kinematics import jacobian
from robot.pin_model import ChainModel
from robot.plant_params import PayloadSpec


@dataclass(frozen=True)
class LegDynamics:
    """Nominal leg-space terms at one pose.

    Attributes:
        inertia: Lambda = S^T M S, (6, 6) [kg].
        gravity_forces: S^T g, the leg forces that balance gravity, (6,) [N].
    """

    inertia: np.ndarray
    gravity_forces: np.ndarray


def _pose_arrays(p, R) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(p, dtype=float)
    R = np.asarray(R, dtype=float)
    if p.shape != (3,) or R.shape != (3, 3):
        raise RobotError(f"pose must be p (3,) and R (3, 3), got {p.shape} and {R.shape}")
    return p, R


def _check_pose(p: np.ndarray, R: np.ndarray) -> None:
    """RobotError unless p is finite and R a proper rotation (|R^T R - I| <= 1e-6 entry by
    entry, det > 0); in Python floats (numpy's reductions cost ~1 us each here)."""
    (a, b, c), (d, e, f), (g, h, i) = R.tolist()
    if not math.isfinite(sum(p.tolist()) + a + b + c + d + e + f + g + h + i):
        raise RobotError("pose must be finite")
    gram = (  # R^T R - I: its six distinct entries
        a * a + d * d + g * g - 1.0,
        b * b + e * e + h * h - 1.0,
        c * c + f * f + i * i - 1.0,
        a * b + d * e + g * h,
        a * c + d * f + g * i,
        b * c + e * f + h * i,
    )
    if max(map(abs, gram)) > 1e-6:
        raise RobotError("R must be a rotation matrix")
    if a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) <= 0.0:
        raise RobotError("R must be a proper rotation (det +1)")


class NominalModel:
    """Nominal closed-chain model (nominal payload, no friction, no end-stops), leg space.

    Args:
        geometry: the platform.
        gravity: world gravity the controller assumes [m/s^2].
        payload: the load it assumes; None is the nominal payload (what the controllers are
            told). Given the plant's true payload, the terms are the plant's own (used to
            report the true leg-space inertia beside ARSMC's estimate, never to control).
        cache_tolerance: poses whose position [m] and rotation-matrix entries differ from the
            cached one by at most this reuse the cached terms; 0 means exact match only.
    """

    def __init__(
        self,
        geometry: StewartGeometry,
        gravity=(0.0, 0.0, -9.81),
        cache_tolerance: float = 0.0,
        payload: PayloadSpec | None = None,
    ):
        if not np.isfinite(cache_tolerance) or cache_tolerance < 0.0:
            raise RobotError(f"cache_tolerance must be >= 0, got {cache_tolerance}")
        self.geometry = geometry
        self.cache_tolerance = float(cache_tolerance)
        self._chain = ChainModel(geometry, payload=payload, gravity=gravity)
        self._zero_v = np.zeros(self._chain.model.nv)
        self._prox = pin.ProximalSettings(1e-12, 0.0, 1)
        (self._consts,) = closed_chain_constants(self._chain)
        self._key: list[float] | None = None  # p and R of the cached pose
        self._cached: tuple[np.ndarray, np.ndarray, LegDynamics] | None = None

    @property
    def chain(self) -> ChainModel:
        """The underlying Pinocchio chain (read-only use)."""
        return self._chain

    def leg_dynamics(self, p, R) -> LegDynamics:
        """Leg-space inertia and gravity forces at the platform pose (p [m], R)."""
        p, R = _pose_arrays(p, R)
        return self._evaluate(p, R)[2]

    def gravity_leg_forces(self, p, R) -> np.ndarray:
        """Leg forces (6,) [N] holding the platform statically at (p, R), leg masses included."""
        return self.leg_dynamics(p, R).gravity_forces.copy()

    def leg_inertia(self, p, R) -> np.ndarray:
        """Leg-space inertia Lambda = S^T M S, (6, 6) [kg]."""
        return self.leg_dynamics(p, R).inertia.copy()

    def bias_leg_forces(self, p, R, v_origin, w) -> np.ndarray:
        """Velocity-dependent leg forces S^T (C v + M Sdot ldot), (6,) [N].

        ``v_origin`` [m/s] and ``w`` [rad/s] are the platform twist in world axes.
        """
        p, R = _pose_arrays(p, R)
        twist = np.concatenate([np.asarray(v_origin, float), np.asarray(w, float)])
        if twist.shape != (6,) or not np.all(np.isfinite(twist)):
            raise RobotError("platform twist must be two finite 3-vectors")
        q, S, dyn = self._evaluate(p, R)
        c = self._chain
        v = S @ (jacobian(self.geometry, p, R) @ twist)
        ddq = pin.constraintDynamics(c.model, c.data, q, v, self._zero_v, c.cms, c.cds, self._prox)
        ldd0 = ddq[c.idx.prismatic_v]
        return -dyn.inertia @ ldd0 - dyn.gravity_forces

    def _evaluate(self, p: np.ndarray, R: np.ndarray):
        values = p.tolist() + R.ravel().tolist()  # 12 floats: Python beats numpy here
        key = self._key
        if key is not None:
            tol = self.cache_tolerance  # an exact match is within any tolerance (NaN is not)
            if all(abs(a - b) <= tol for a, b in zip(values, key, strict=True)):
                return self._cached
        _check_pose(p, R)
        c = self._chain
        q = c.configuration(p, R)
        # M (upper triangle) and g from Pinocchio, then S and its products from the loops'
        # analytic Jacobians (compiled, robot/closed_chain_kernel.py): ~2.5 us, against ~12 us
        # for Pinocchio's joint and loop Jacobians and the 18 x 18 solve for S
        M = pin.crba(c.model, c.data, q)
        g = pin.computeGeneralizedGravity(c.model, c.data, q)
        S, inertia, gravity = np.empty((c.model.nv, 6)), np.empty((6, 6)), np.empty(6)
        if not _leg_space_terms(q, M, g, self._consts, S, inertia, gravity):
            raise RobotError("singular closed-chain configuration: passive joints undetermined")
        dyn = LegDynamics(inertia=inertia, gravity_forces=gravity)
        dyn.inertia.flags.writeable = False
        dyn.gravity_forces.flags.writeable = False
        self._key, self._cached = values, (q, S, dyn)
        return self._cached
