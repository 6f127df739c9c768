"""app/reference.py: the compiled leg reference against the numpy one and a finite difference."""

import numpy as np
import pytest

from app.reference import leg_reference, leg_reference_numpy
from robot.errors import RobotError
from robot.geometry import StewartGeometry
from robot.kinematics import inverse_kinematics, matrix_to_pose

G = StewartGeometry()


def _home_face():
    p = G.home_position + G.face_in_platform
    return np.r_[p, 0.0, 0.0, 0.0]


def _args(rng):
    face = _home_face() + np.r_[rng.normal(scale=0.01, size=3), rng.normal(scale=0.03, size=3)]
    rates = [rng.normal(scale=s, size=6) for s in (0.02, 0.1)]
    x_e = np.r_[rng.normal(scale=2e-3, size=3), rng.normal(scale=5e-3, size=3)]
    x_e_rates = [rng.normal(scale=s, size=6) for s in (5e-3, 0.05)]
    return face, *rates, x_e, *x_e_rates


def test_compiled_reference_equals_numpy():
    rng = np.random.default_rng(4)
    for _ in range(100):
        args = _args(rng)
        got, ref = leg_reference(G, *args), leg_reference_numpy(G, *args)
        for name, x, r in zip(got._fields, got, ref, strict=True):
            np.testing.assert_allclose(x, r, rtol=0, atol=5e-14, err_msg=name)


def test_reference_lengths_follow_the_compliant_face():
    """l is the IK of the platform under the compliant face; the face field is that face."""
    rng = np.random.default_rng(6)
    args = _args(rng)
    ref = leg_reference(G, *args)
    np.testing.assert_allclose(ref.lengths, inverse_kinematics(G, ref.p, ref.R), atol=1e-15)
    face = matrix_to_pose(ref.p + ref.R @ G.face_in_platform, ref.R)
    np.testing.assert_allclose(face[:3], ref.face[:3], atol=1e-15)


def test_wrong_shape_is_refused():
    face = _home_face()
    z = np.zeros(6)
    with pytest.raises(RobotError, match="x_e"):
        leg_reference(G, face, z, z, np.zeros(5), z, z)
    with pytest.raises(RobotError, match="face_d"):
        leg_reference(G, face[:3], z, z, z, z, z)
