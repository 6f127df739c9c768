"""app/upper/reference.py: the compiled leg reference against the numpy one, and its invariants."""

import math

import numpy as np
import pytest

from app.upper.reference import checked_leg_reference, leg_reference, leg_reference_numpy
from robot.errors import RobotError
from robot.geometry import StewartGeometry
from robot.kinematics import inverse_kinematics, matrix_to_pose, pose_to_matrix
from robot.reachability import check_pose, sample_reachable

G = StewartGeometry()
HOME6 = np.r_[G.home_position, 0.0, 0.0, 0.0]


@pytest.fixture(scope="module")
def poses() -> np.ndarray:
    """300 seeded platform poses [x, y, z, rx, ry, rz] drawn from the reachable workspace."""
    return sample_reachable(G, np.random.default_rng(20250117), 300)


def _face6(pose6: np.ndarray) -> np.ndarray:
    """The end-face 6-vector of the platform pose (same rpy, face centre position)."""
    p, R = pose_to_matrix(pose6)
    return np.r_[p + R @ G.face_in_platform, pose6[3:]]


def _motion(rng: np.random.Generator):
    """Planned face rates and accelerations, and an admittance offset with its rates (6,) each."""
    face_d_dot = np.r_[rng.normal(scale=0.05, size=3), rng.normal(scale=0.2, size=3)]
    face_d_ddot = np.r_[rng.normal(scale=0.5, size=3), rng.normal(scale=2.0, size=3)]
    x_e = np.r_[rng.normal(scale=3e-3, size=3), rng.normal(scale=0.02, size=3)]
    x_e_dot = rng.normal(scale=0.01, size=6)
    x_e_ddot = rng.normal(scale=0.1, size=6)
    return face_d_dot, face_d_ddot, x_e, x_e_dot, x_e_ddot


def test_compiled_reference_equals_numpy_across_the_workspace(poses):
    rng = np.random.default_rng(2)
    names = ("p", "R", "face", "lengths", "rates", "accelerations")
    worst = dict.fromkeys(names, 0.0)
    for pose6 in poses:
        args = (_face6(pose6), *_motion(rng))
        got, ref = leg_reference(G, *args), leg_reference_numpy(G, *args)
        for name, x, r in zip(names, got, ref, strict=True):
            worst[name] = max(worst[name], float(np.abs(x - r).max()))
    assert max(worst["p"], worst["R"], worst["face"], worst["lengths"]) <= 1e-15
    assert worst["rates"] <= 1e-15 and worst["accelerations"] <= 1e-13


def test_nan_inputs_reach_the_same_outputs_as_numpy():
    """A NaN in any input entry makes exactly the outputs NaN that the numpy path makes NaN."""
    rng = np.random.default_rng(4)
    base = (_face6(HOME6 + np.array([0.01, 0.02, -0.01, 0.03, 0.02, -0.05])), *_motion(rng))
    for k in range(36):
        args = [x.copy() for x in base]
        args[k // 6][k % 6] = math.nan
        got, ref = leg_reference(G, *args), leg_reference_numpy(G, *args)
        for x, r in zip(got, ref, strict=True):
            np.testing.assert_array_equal(np.isnan(x), np.isnan(r), err_msg=f"input entry {k}")
    # an infinite angle: a non-finite pose, refused by the reachability check
    args = [x.copy() for x in base]
    args[0][4] = math.inf
    ref = leg_reference(G, *args)
    assert check_pose(G, ref.p, ref.R).reasons == ("non-finite pose",)


def test_reference_lengths_follow_the_compliant_face():
    """l is the IK of the platform under the compliant face; the face field is that face."""
    rng = np.random.default_rng(6)
    pose6 = HOME6 + np.r_[rng.normal(scale=0.01, size=3), rng.normal(scale=0.03, size=3)]
    args = (_face6(pose6), *_motion(rng))
    ref = leg_reference(G, *args)
    np.testing.assert_allclose(ref.lengths, inverse_kinematics(G, ref.p, ref.R), atol=1e-15)
    face = matrix_to_pose(ref.p + ref.R @ G.face_in_platform, ref.R)
    np.testing.assert_allclose(face[:3], ref.face[:3], atol=1e-15)


def test_wrong_shape_is_refused():
    face = _face6(HOME6)
    z = np.zeros(6)
    with pytest.raises(RobotError, match="x_e"):
        leg_reference(G, face, z, z, np.zeros(5), z, z)
    with pytest.raises(RobotError, match="face_d"):
        leg_reference(G, face[:3], z, z, z, z, z)


def test_checked_reference_is_the_reference_and_its_reachability(poses):
    """checked_leg_reference gives leg_reference's arrays and check_pose's verdict bit for bit,
    inside the workspace, pushed outside it (offsets up to 0.3 m and 0.5 rad), at two margins,
    and for a non-finite offset."""
    rng = np.random.default_rng(7)
    verdicts = set()
    for k, pose6 in enumerate(poses[:150]):
        face_d = _face6(pose6)
        face_d_dot, face_d_ddot, x_e, x_e_dot, x_e_ddot = _motion(rng)
        if k % 3 == 1:  # far out: some of these leave the workspace
            x_e = np.r_[rng.uniform(-0.3, 0.3, 3), rng.uniform(-0.5, 0.5, 3)]
        if k == 2:
            x_e = np.r_[np.nan, x_e[1:]]
        margin = 0.05 if k % 2 else 0.0
        args = (G, face_d, face_d_dot, face_d_ddot, x_e, x_e_dot, x_e_ddot)
        ref, reachable = checked_leg_reference(*args, margin)
        expected = leg_reference(*args)
        for a, b in zip(ref, expected, strict=True):
            np.testing.assert_array_equal(a, b)
        assert reachable is check_pose(G, expected.p, expected.R, margin=margin).reachable
        verdicts.add(reachable)
    assert verdicts == {True, False}
