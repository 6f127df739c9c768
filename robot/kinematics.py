"""Closed-form inverse kinematics of the Stewart platform.

A pose is the platform frame in the world: position ``p`` [m] (3,) and rotation ``R`` (3, 3).
The Cartesian 6-vector form is [x, y, z, rx, ry, rz] with R = Rz(rz) Ry(ry) Rx(rx)
(extrinsic X-Y-Z, the URDF "rpy" convention) [m, rad].
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from robot.geometry import StewartGeometry


def pose_to_matrix(pose6) -> tuple[np.ndarray, np.ndarray]:
    """[x, y, z, rx, ry, rz] [m, rad] -> (p (3,), R (3, 3))."""
    pose6 = np.asarray(pose6, dtype=float)
    return pose6[:3].copy(), Rotation.from_euler("xyz", pose6[3:]).as_matrix()


def matrix_to_pose(p, R) -> np.ndarray:
    """(p, R) -> [x, y, z, rx, ry, rz] [m, rad]."""
    return np.concatenate([np.asarray(p, float), Rotation.from_matrix(R).as_euler("xyz")])


def leg_vectors(geometry: StewartGeometry, p, R) -> np.ndarray:
    """Vectors from each base joint to its platform joint, world frame, shape (6, 3) [m]."""
    return (np.asarray(R) @ geometry.platform_points.T).T + np.asarray(p) - geometry.base_points


def inverse_kinematics(geometry: StewartGeometry, p, R) -> np.ndarray:
    """Leg lengths [m], shape (6,), for the platform pose (p, R). Closed form, no limits."""
    return np.linalg.norm(leg_vectors(geometry, p, R), axis=1)
