"""The one place quaternion conventions meet: Pinocchio and scipy store (x, y, z, w), viser
(w, x, y, z). Every conversion in the project goes through these functions (tested in
tests/app/test_console_scene.py)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def quat_xyzw_to_wxyz(q) -> np.ndarray:
    """Scalar-last (x, y, z, w) quaternions (Pinocchio, scipy) -> viser's (w, x, y, z).

    Works on one quaternion (4,) or a stack (..., 4); returns a new float array.
    """
    q = np.asarray(q, dtype=float)
    if q.shape[-1] != 4:
        raise ValueError(f"a quaternion has 4 components, got shape {q.shape}")
    return np.concatenate([q[..., 3:4], q[..., 0:3]], axis=-1)


def rotation_wxyz(R) -> np.ndarray:
    """Rotation matrix (3, 3) or stack (n, 3, 3) -> viser (w, x, y, z) quaternion(s)."""
    return quat_xyzw_to_wxyz(Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat())


def wxyz_to_matrix(q) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion given as viser's (w, x, y, z)."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
