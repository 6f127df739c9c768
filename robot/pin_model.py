"""Pinocchio model of the Stewart platform with its six kinematic loops, and closed-chain maps.

The tree comes from the URDF (robot/urdf.py): per leg ``leg{i}_u1`` (RX), ``leg{i}_u2`` (RY),
``leg{i}_prismatic`` (PZ, value l - l0), and the floating ``platform_joint`` whose origin is the
home pose, so its free-flyer coordinates are relative to home. Pinocchio puts the free-flyer last
(q[18:25] = [x, y, z, qx, qy, qz, qw] relative to home, v[18:24] = [v, w] in platform axes).

Each loop is closed by a ``CONTACT_3D`` rigid constraint between the leg rod's tip (the
``leg{i}_rod`` frame, at the platform joint centre) and the platform joint point.

:class:`ChainModel` owns one ``pin.Model`` (never shared: each instance loads its own) and the
maps between platform pose/twist, leg rates and the full 25/24-dimensional q/v.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dgesv as _dgesv

from robot.errors import RobotError
from robot.geometry import StewartGeometry
from robot.kinematics import jacobian
from robot.plant_kernel import close_loops as _close_loops_kernel
from robot.plant_kernel import configuration as _configuration_kernel
from robot.plant_params import PayloadSpec
from robot.urdf import build_urdf, urdf_path

N_LEGS = 6


def _load_tree(geometry: StewartGeometry) -> pin.Model:
    """A fresh model: the checked-in URDF for the default geometry, else one generated."""
    path = urdf_path()
    if geometry == StewartGeometry() and path.exists():
        return pin.buildModelFromUrdf(str(path))
    return pin.buildModelFromXML(build_urdf(geometry))


def _index(idx: np.ndarray):
    """A basic slice for an arithmetic index array (views and fast assignment), else idx."""
    if len(idx) > 1:
        step = int(idx[1] - idx[0])
        if step > 0 and np.array_equal(idx, np.arange(idx[0], idx[-1] + 1, step)):
            return slice(int(idx[0]), int(idx[-1]) + 1, step)
    return idx


def _payload_inertia(payload: PayloadSpec, sensor_in_platform: np.ndarray) -> pin.Inertia:
    """Spatial inertia of ``payload`` expressed in the platform joint frame."""
    com = sensor_in_platform + np.asarray(payload.com_in_sensor)
    return pin.Inertia(payload.mass, com, payload.inertia_matrix)


@dataclass(frozen=True)
class ChainIndices:
    """Index arrays into Pinocchio's q and v for the closed chain."""

    prismatic_q: np.ndarray  # (6,)
    prismatic_v: np.ndarray  # (6,)
    u1_v: np.ndarray  # (6,)
    u2_v: np.ndarray  # (6,)
    platform_joint: int
    ff_q: int  # first q index of the free-flyer
    ff_v: int  # first v index of the free-flyer
    prismatic_joints: tuple[int, ...]
    u1_joints: tuple[int, ...]


class ChainModel:
    """One Pinocchio model of the closed chain, with its payload and gravity.

    Args:
        geometry: the platform.
        payload: the load beyond the sensor flange; the nominal cuboid of the URDF is removed
            from the platform body and this one added. None keeps the nominal payload.
        gravity: world gravity [m/s^2].
        baumgarte: (Kp [1/s^2], Kd [1/s]) of the loop constraints' stabilisation.

    It owns its ``pin.Data`` and constraint data (scratch space for every method): one
    instance per user, not thread-safe.
    """

    def __init__(
        self,
        geometry: StewartGeometry,
        payload: PayloadSpec | None = None,
        gravity=(0.0, 0.0, -9.81),
        baumgarte: tuple[float, float] = (1e4, 200.0),
    ):
        self.geometry = geometry
        self.payload = payload or PayloadSpec.nominal(geometry)
        model = _load_tree(geometry)
        model.gravity = pin.Motion(np.asarray(gravity, dtype=float), np.zeros(3))
        jp = model.getJointId("platform_joint")
        nominal = _payload_inertia(PayloadSpec.nominal(geometry), geometry.sensor_in_platform)
        true = _payload_inertia(self.payload, geometry.sensor_in_platform)
        model.inertias[jp] = model.inertias[jp] - nominal + true
        self.model = model
        pj = tuple(model.getJointId(f"leg{i}_prismatic") for i in range(N_LEGS))
        u1 = tuple(model.getJointId(f"leg{i}_u1") for i in range(N_LEGS))
        u2 = tuple(model.getJointId(f"leg{i}_u2") for i in range(N_LEGS))
        self.idx = ChainIndices(
            prismatic_q=np.array([model.idx_qs[j] for j in pj]),
            prismatic_v=np.array([model.idx_vs[j] for j in pj]),
            u1_v=np.array([model.idx_vs[j] for j in u1]),
            u2_v=np.array([model.idx_vs[j] for j in u2]),
            platform_joint=jp,
            ff_q=model.idx_qs[jp],
            ff_v=model.idx_vs[jp],
            prismatic_joints=pj,
            u1_joints=u1,
        )
        self.home = np.array(model.jointPlacements[jp].translation)
        # leg base frames, base points and home lengths as the model holds them (the URDF
        # rounds to 12 digits), so configuration() closes the model's loops to ~1e-16 m
        self.leg_rotations = np.array([model.jointPlacements[j].rotation for j in u1])
        self.base_points = np.array([model.jointPlacements[j].translation for j in u1])
        self.l0 = np.array([model.jointPlacements[j].translation[2] for j in pj])
        self.platform_points = geometry.platform_points
        self.tip_placements = tuple(
            model.frames[model.getFrameId(f"leg{i}_rod")].placement for i in range(N_LEGS)
        )
        self._platform_points_t = np.ascontiguousarray(self.platform_points.T)
        # leg axes: _leg_axes[k, i] = column k of leg i's base rotation, so that
        # vecdot(_leg_axes, d) = (R_leg_i^T d_i)_k for the (6, 3) leg vectors d
        self._leg_axes = np.ascontiguousarray(self.leg_rotations.transpose(2, 0, 1))
        self._platform_placement = model.jointPlacements[jp]
        self._platform_placement_inv = self._platform_placement.inverse()
        self._passive_v = np.setdiff1d(np.arange(model.nv), self.idx.prismatic_v)
        self._n_passive = len(self._passive_v)
        self._passive_first = np.concatenate((self._passive_v, self.idx.prismatic_v))
        self._u1_q, self._u2_q = _index(self.idx.u1_v), _index(self.idx.u2_v)
        self._prismatic_q = _index(self.idx.prismatic_q)
        placement, inverse = self._platform_placement, self._platform_placement_inv
        legs = (  # the leg arguments of robot.plant_kernel.leg_joints
            np.ascontiguousarray(self.platform_points, dtype=float),
            np.ascontiguousarray(self.base_points),
            np.ascontiguousarray(self.leg_rotations),
            np.ascontiguousarray(self.l0),
            np.ascontiguousarray(self.idx.u1_v, dtype=np.int64),  # revolute: q index == v index
            np.ascontiguousarray(self.idx.u2_v, dtype=np.int64),
            np.ascontiguousarray(self.idx.prismatic_q, dtype=np.int64),
        )
        ff = self.idx.ff_q
        self._configuration_args = (
            *legs,
            ff,
            np.array(inverse.rotation),
            np.array(inverse.translation),
        )
        self._closure_args = (
            ff,
            np.array(placement.rotation),
            np.array(placement.translation),
            *legs,
        )
        basis = np.zeros((model.nv, N_LEGS))
        basis[self.idx.prismatic_v] = np.eye(N_LEGS)
        self._basis_template = basis
        self.data = model.createData()
        self.cms, self.cds = self._constraints(*baumgarte)
        pin.initConstraintDynamics(model, self.data, self.cms, self.cds)

    # -- constraints -------------------------------------------------------------------------
    def _constraints(self, kp: float, kd: float):
        """(StdVec_RigidConstraintModel, StdVec_RigidConstraintData) closing the six loops."""
        cms = pin.StdVec_RigidConstraintModel()
        for i in range(N_LEGS):
            cm = pin.RigidConstraintModel(
                pin.ContactType.CONTACT_3D,
                self.model,
                self.idx.prismatic_joints[i],
                self.tip_placements[i],
                self.idx.platform_joint,
                pin.SE3(np.eye(3), self.platform_points[i]),
                pin.ReferenceFrame.LOCAL,
            )
            cm.setBaumgarteCorrectorParameters(pin.BaumgarteCorrectorParameters(kp, kd))
            cms.append(cm)
        cds = pin.StdVec_RigidConstraintData()
        for cm in cms:
            cds.append(cm.createData())
        return cms, cds

    # -- configuration <-> pose ----------------------------------------------------------------
    def platform_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Platform frame (p [m], R) in the world for the configuration ``q``."""
        f = self.idx.ff_q
        oMp = self._platform_placement * pin.XYZQUATToSE3(q[f : f + 7])
        return np.array(oMp.translation), np.array(oMp.rotation)

    def configuration(self, p, R) -> np.ndarray:
        """The tree configuration q (nq,) that closes every loop at the platform pose (p, R),
        compiled (:func:`robot.plant_kernel.configuration`, ~1 us against ~10 us for
        :meth:`configuration_numpy`, which it equals to round-off). ``R`` must be a rotation
        matrix (not checked here)."""
        q = np.empty(self.model.nq)
        p, R = np.array(p, dtype=float), np.array(R, dtype=float)  # one kind of argument
        _configuration_kernel(p, R, *self._configuration_args, q)
        return q

    def configuration_numpy(self, p, R) -> np.ndarray:
        """The tree configuration q (25,) that closes every loop at the platform pose (p, R).

        ``R`` must be a rotation matrix (not checked here). Universal angles from the leg
        vector d in each leg's base frame (the leg points along ``R_leg Rx(a1) Ry(a2) e_z``, so
        a1 = atan2(-d_y, d_z), a2 = atan2(d_x, hypot(d_y, d_z))), prismatic = |d| - l0,
        free-flyer relative to the home placement.
        """
        p = np.asarray(p, dtype=float)
        R = np.asarray(R, dtype=float)
        d = (R @ self._platform_points_t).T + (p - self.base_points)
        x, y, z = np.vecdot(self._leg_axes, d)  # R_leg^T d
        h = np.hypot(y, z)
        q = np.empty(self.model.nq)
        q[self._u1_q] = np.arctan2(-y, z)  # revolute joints: q index == v index
        q[self._u2_q] = np.arctan2(x, h)
        q[self._prismatic_q] = np.hypot(x, h) - self.l0
        f = self.idx.ff_q
        q[f : f + 7] = pin.SE3ToXYZQUAT(self._platform_placement_inv * pin.SE3(R, p))
        return q

    def constraint_jacobian(self, q: np.ndarray) -> np.ndarray:
        """Jc (18, 24) of the six loops at ``q`` (Jc @ v = relative tip velocities)."""
        pin.computeJointJacobians(self.model, self.data, q)
        for cm, cd in zip(self.cms, self.cds, strict=True):
            cm.calc(self.model, self.data, cd)  # required before getConstraintsJacobian
        return pin.getConstraintsJacobian(self.model, self.data, self.cms, self.cds)

    def leg_space_basis(self, q: np.ndarray) -> np.ndarray:
        """S (24, 6): all joint velocities = S @ leg rates (the loops' velocity null space).

        The prismatic rows are the identity; the others solve Jc S = 0. Valid where the
        passive joints are determined by the leg rates (away from singular poses).
        """
        return self.basis_from_jacobian(self.constraint_jacobian(q))

    def basis_from_jacobian(self, jc: np.ndarray) -> np.ndarray:
        """S (24, 6) from the loops' Jacobian Jc (18, 24); see :meth:`leg_space_basis`."""
        cols = jc.take(self._passive_first, axis=1)  # passive columns, then prismatic
        k = self._n_passive
        _, _, x, info = _dgesv(cols[:, :k], cols[:, k:])
        if info != 0:
            raise RobotError("singular closed-chain configuration: passive joints undetermined")
        S = self._basis_template.copy()
        S[self._passive_v] = -x
        return S

    def twist_to_velocity(self, q: np.ndarray, v_origin, w) -> np.ndarray:
        """Full v (24,) consistent with the loops for the platform twist (world axes) at q."""
        p, R = self.platform_pose(q)
        rates = jacobian(self.geometry, p, R) @ np.concatenate([v_origin, w])
        return self.leg_space_basis(q) @ rates

    # -- loop closure -----------------------------------------------------------------------
    def tip_points(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(leg tip points (6, 3), platform joint points (6, 3)) in the world [m] at ``q``."""
        pin.forwardKinematics(self.model, self.data, q)
        oMi = self.data.oMi
        tips = np.array(
            [
                (oMi[j] * tip).translation
                for j, tip in zip(self.idx.prismatic_joints, self.tip_placements, strict=True)
            ]
        )
        oMp = oMi[self.idx.platform_joint]
        return tips, (oMp.rotation @ self._platform_points_t).T + oMp.translation

    def close_loops(self, q: np.ndarray) -> tuple[np.ndarray, float]:
        """(q with the legs' joints re-solved from the platform pose so every loop closes to
        round-off, residual of ``q`` before that [m]).

        A coordinate projection onto the loops that keeps the free-flyer (the platform pose)
        and moves only the universal and prismatic joints; analytic and compiled
        (:func:`robot.plant_kernel.close_loops`, ~1.5 us; :meth:`close_loops_numpy` is the
        reference it is tested against, ~25 us).
        """
        q = np.ascontiguousarray(q, dtype=float)
        out = np.empty_like(q)
        residual = _close_loops_kernel(q, *self._closure_args, out)
        return out, residual

    def close_loops_numpy(self, q: np.ndarray) -> tuple[np.ndarray, float]:
        """:meth:`close_loops` in numpy and Pinocchio (the reference)."""
        p, R = self.platform_pose(q)
        closed = self.configuration_numpy(p, R)
        f = self.idx.ff_q
        closed[f : f + 7] = q[f : f + 7]  # keep the free-flyer bit for bit
        a1, a2 = q[self._u1_q], q[self._u2_q]
        c2 = np.cos(a2)
        # leg direction in its base frame: Rx(a1) Ry(a2) e_z
        local = np.array([np.sin(a2), -np.sin(a1) * c2, np.cos(a1) * c2]).T[:, :, None]
        lengths = self.l0 + q[self._prismatic_q]
        tips = lengths[:, None] * (self.leg_rotations @ local)[:, :, 0] + self.base_points
        diff = tips - (R @ self._platform_points_t).T - p
        return closed, float(np.sqrt((diff * diff).sum(axis=1).max()))

    def constraint_residual(self, q: np.ndarray) -> float:
        """Largest distance between a leg tip and its platform joint point [m] at ``q``."""
        tips, points = self.tip_points(q)
        diff = tips - points
        return float(np.sqrt(np.einsum("ij,ij->i", diff, diff).max()))
