"""Small SO(3) helpers: skew matrix, roll-pitch-yaw <-> rotation matrix.

Convention: ``R = Rz(rz) @ Ry(ry) @ Rx(rx)`` (extrinsic X, then Y, then Z), angles [rad],
matching the Cartesian 6-vector order [X, Y, Z, RX, RY, RZ].
"""

from __future__ import annotations

import math

import numpy as np


def skew(v: np.ndarray) -> np.ndarray:
    """The 3x3 matrix ``[v]x`` with ``[v]x @ w == cross(v, w)``."""
    x, y, z = (float(c) for c in v)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def rpy_to_matrix(rx: float, ry: float, rz: float) -> np.ndarray:
    """Rotation matrix ``Rz(rz) Ry(ry) Rx(rx)`` [rad]."""
    cx, sx = math.cos(rx), math.sin(rx)
    cy, sy = math.cos(ry), math.sin(ry)
    cz, sz = math.cos(rz), math.sin(rz)
    return np.array(
        [
            [cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx],
            [sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx],
            [-sy, cy * sx, cy * cx],
        ]
    )


def matrix_to_rpy(r: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`rpy_to_matrix` with ry in [-pi/2, pi/2] (rx = 0 at the singularity)."""
    sy = -float(r[2, 0])
    ry = math.asin(max(-1.0, min(1.0, sy)))
    if abs(sy) > 1.0 - 1e-12:
        # Gimbal lock: only rz -/+ rx is defined; put it all in rz.
        return 0.0, ry, math.atan2(-float(r[0, 1]), float(r[1, 1]))
    return (
        math.atan2(float(r[2, 1]), float(r[2, 2])),
        ry,
        math.atan2(float(r[1, 0]), float(r[0, 0])),
    )
