"""Kinematics: IK/FK round trip, Jacobian and its rate against finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from scipy.spatial.transform import Rotation

from robot import kinematics as kin
from robot.errors import RobotError, UnreachablePoseError
from robot.geometry import StewartGeometry
from robot.reachability import sample_reachable

G = StewartGeometry()


@pytest.fixture(scope="module")
def poses() -> np.ndarray:
    """200 seeded poses [x, y, z, rx, ry, rz] sampled uniformly from the reachable workspace."""
    return sample_reachable(G, np.random.default_rng(20240611), 200)


def _twist(rng: np.random.Generator, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    return scale * rng.normal(size=3) * 0.1, scale * rng.normal(size=3) * 0.3


# -- rotations -----------------------------------------------------------------------------------
def test_pose_to_matrix_is_scipy_extrinsic_xyz_and_round_trips(poses):
    for pose6 in poses[:50]:
        p, R = kin.pose_to_matrix(pose6)
        np.testing.assert_allclose(R, Rotation.from_euler("xyz", pose6[3:]).as_matrix(), atol=1e-15)
        rx, ry, rz = pose6[3:]
        Rx, Ry, Rz = (
            Rotation.from_euler(a, t).as_matrix() for a, t in zip("xyz", (rx, ry, rz), strict=True)
        )
        np.testing.assert_allclose(R, Rz @ Ry @ Rx, atol=1e-15)
        np.testing.assert_allclose(kin.matrix_to_pose(p, R), pose6, atol=1e-14)


def test_so3_exp_matches_matrix_exponential():
    rng = np.random.default_rng(1)
    for scale in (1e-12, 1e-9, 1e-5, 0.3, 2.5):
        w = scale * rng.normal(size=3)
        np.testing.assert_allclose(kin.so3_exp(w), scipy.linalg.expm(kin.skew(w)), atol=1e-15)
    np.testing.assert_allclose(
        kin.skew([1.0, 2.0, 3.0]) @ [4.0, 5.0, 6.0], np.cross([1, 2, 3], [4, 5, 6])
    )


def test_rpy_rate_matrix_maps_rpy_rates_to_world_angular_velocity(poses):
    rng = np.random.default_rng(2)
    h = 1e-6
    for pose6 in poses[:20]:
        rpy, rpy_dot = pose6[3:], rng.normal(size=3)
        R_plus = kin.pose_to_matrix(np.r_[0, 0, 0, rpy + h * rpy_dot])[1]
        R_minus = kin.pose_to_matrix(np.r_[0, 0, 0, rpy - h * rpy_dot])[1]
        R = kin.pose_to_matrix(pose6)[1]
        W = (R_plus - R_minus) / (2 * h) @ R.T  # = [w]x
        w = np.array([W[2, 1], W[0, 2], W[1, 0]])
        np.testing.assert_allclose(kin.rpy_rate_matrix(rpy) @ rpy_dot, w, atol=1e-8)


# -- inverse and forward kinematics --------------------------------------------------------------
def test_inverse_kinematics_at_home_and_in_closed_form(poses):
    np.testing.assert_allclose(
        kin.inverse_kinematics(G, G.home_position, np.eye(3)), G.home_leg_lengths, atol=1e-15
    )
    for pose6 in poses[:10]:
        p, R = kin.pose_to_matrix(pose6)
        for i in range(6):
            expected = np.linalg.norm(p + R @ G.platform_points[i] - G.base_points[i])
            assert kin.inverse_kinematics(G, p, R)[i] == pytest.approx(expected, abs=1e-15)
        lengths, J = kin.inverse_kinematics_with_jacobian(G, p, R)
        np.testing.assert_array_equal(lengths, kin.inverse_kinematics(G, p, R))
        np.testing.assert_array_equal(J, kin.jacobian(G, p, R))
        np.testing.assert_allclose(
            kin.leg_vectors(G, p, R), p + G.platform_points @ R.T - G.base_points
        )


def test_ik_fk_round_trip_on_200_reachable_poses(poses):
    assert len(poses) >= 200
    for pose6 in poses:
        p, R = kin.pose_to_matrix(pose6)
        lengths = kin.inverse_kinematics(G, p, R)
        p_fk, R_fk = kin.forward_kinematics(G, lengths)
        np.testing.assert_allclose(
            kin.inverse_kinematics(G, p_fk, R_fk), lengths, atol=1e-10, rtol=0
        )
        np.testing.assert_allclose(p_fk, p, atol=1e-10, rtol=0)
        np.testing.assert_allclose(R_fk, R, atol=1e-10, rtol=0)
        np.testing.assert_allclose(R_fk.T @ R_fk, np.eye(3), atol=1e-13)


def test_fk_from_a_far_guess(poses):
    """Start at the far side of the workspace: damped Newton still finds the same pose."""
    target, guess = (
        poses[0],
        poses[int(np.argmax(np.abs(poses - poses[0]) @ [1, 1, 1, 0.3, 0.3, 0.3]))],
    )
    p, R = kin.pose_to_matrix(target)
    p0, R0 = kin.pose_to_matrix(guess)
    assert np.linalg.norm(p0 - p) > 0.1
    p_fk, R_fk = kin.forward_kinematics(G, kin.inverse_kinematics(G, p, R), p0, R0)
    np.testing.assert_allclose(p_fk, p, atol=1e-10, rtol=0)
    np.testing.assert_allclose(R_fk, R, atol=1e-10, rtol=0)
    # a guess outside the workspace altogether (0.55 m too high, turned 40 deg)
    p_fk, R_fk = kin.forward_kinematics(
        G,
        kin.inverse_kinematics(G, p, R),
        p + np.array([0.1, -0.2, 0.55]),
        kin.so3_exp([0.3, -0.2, 0.5]),
    )
    np.testing.assert_allclose(p_fk, p, atol=1e-10, rtol=0)


def test_fk_refuses_lengths_outside_the_workspace():
    # every leg 5 mm beyond the stroke: FK converges (pure heave) but lands out of stroke
    with pytest.raises(UnreachablePoseError) as info:
        kin.forward_kinematics(G, G.leg_length_max + 0.005)
    assert len(info.value.reasons) == 6
    assert all("length" in r and "above max" in r for r in info.value.reasons)
    # the mirror assembly (platform below the base) solves the same lengths: refused
    with pytest.raises(UnreachablePoseError) as info:
        kin.forward_kinematics(G, G.home_leg_lengths, p0=[0.0, 0.0, -G.nominal_height])
    assert any("universal joint angle" in r for r in info.value.reasons)
    p, _ = kin.forward_kinematics(
        G, G.home_leg_lengths, p0=[0.0, 0.0, -G.nominal_height], check_workspace=False
    )
    np.testing.assert_allclose(p, [0.0, 0.0, -G.nominal_height], atol=1e-10)


def test_fk_refuses_impossible_and_bad_lengths():
    impossible = G.home_leg_lengths.copy()
    impossible[0] = 0.05  # shorter than any base-platform joint distance allows with the others
    impossible[3] = 2.0
    with pytest.raises(UnreachablePoseError):
        kin.forward_kinematics(G, impossible)
    with pytest.raises(UnreachablePoseError):
        kin.forward_kinematics(G, np.r_[G.home_leg_lengths[:5], math.nan])
    with pytest.raises(UnreachablePoseError):
        kin.forward_kinematics(G, np.r_[G.home_leg_lengths[:5], -0.1])
    with pytest.raises(RobotError):
        kin.forward_kinematics(G, G.home_leg_lengths[:5])
    with pytest.raises(RobotError):
        kin.forward_kinematics(G, G.home_leg_lengths, R0=2.0 * np.eye(3))
    with pytest.raises(RobotError):
        kin.forward_kinematics(G, G.home_leg_lengths, tol=0.0)


def test_bad_shapes_raise_robot_error():
    with pytest.raises(RobotError):
        kin.inverse_kinematics(G, [0.0, 0.0], np.eye(3))
    with pytest.raises(RobotError):
        kin.jacobian(G, G.home_position, np.eye(4))
    with pytest.raises(RobotError):
        kin.pose_to_matrix([0.0, 0.0, 0.0])
    with pytest.raises(RobotError):
        kin.inverse_kinematics("not a geometry", G.home_position, np.eye(3))


# -- Jacobian, its rate, rates and accelerations ---------------------------------------------------
def test_jacobian_matches_central_differences_of_ik(poses):
    h = 1e-6
    for pose6 in poses[:20]:
        p, R = kin.pose_to_matrix(pose6)
        J = kin.jacobian(G, p, R)
        fd = np.empty((6, 6))
        for k in range(3):
            e = np.eye(3)[k] * h
            fd[:, k] = (
                kin.inverse_kinematics(G, p + e, R) - kin.inverse_kinematics(G, p - e, R)
            ) / (2 * h)
            fd[:, 3 + k] = (
                kin.inverse_kinematics(G, p, kin.so3_exp(e) @ R)
                - kin.inverse_kinematics(G, p, kin.so3_exp(-e) @ R)
            ) / (2 * h)
        np.testing.assert_allclose(J, fd, atol=2e-9, rtol=0)


def test_jacobian_dot_matches_differences_of_j_along_a_twist(poses):
    rng = np.random.default_rng(3)
    h = 1e-6
    for pose6 in poses[:20]:
        p, R = kin.pose_to_matrix(pose6)
        v, w = _twist(rng)
        J_plus = kin.jacobian(G, p + h * v, kin.so3_exp(h * w) @ R)
        J_minus = kin.jacobian(G, p - h * v, kin.so3_exp(-h * w) @ R)
        np.testing.assert_allclose(
            kin.jacobian_dot(G, p, R, v, w), (J_plus - J_minus) / (2 * h), atol=2e-8
        )


def test_leg_rates_and_accelerations_along_a_smooth_trajectory(poses):
    """p(t) = p + v t + a t^2 / 2, R(t) = exp([w t + w_dot t^2 / 2]x) R: at t = 0 the angular
    velocity is w and its rate w_dot exactly (the exp map's left Jacobian is I + [phi]x / 2 + ...),
    so first and second central differences of IK give l_dot and l_ddot."""
    rng = np.random.default_rng(4)
    h = 1e-4

    def lengths_at(t, p, R, v, w, a, w_dot):
        return kin.inverse_kinematics(
            G, p + v * t + 0.5 * a * t**2, kin.so3_exp(w * t + 0.5 * w_dot * t**2) @ R
        )

    for pose6 in poses[:20]:
        p, R = kin.pose_to_matrix(pose6)
        v, w = _twist(rng)
        a, w_dot = _twist(rng, scale=5.0)
        args = (p, R, v, w, a, w_dot)
        l_minus, l_0, l_plus = (lengths_at(t, *args) for t in (-h, 0.0, h))
        J, Jdot = kin.jacobian(G, p, R), kin.jacobian_dot(G, p, R, v, w)
        l_dot = kin.leg_rates(G, p, R, v, w)
        l_ddot = kin.leg_accelerations(G, p, R, v, w, a, w_dot)
        np.testing.assert_allclose(l_dot, (l_plus - l_minus) / (2 * h), atol=1e-8)
        np.testing.assert_allclose(l_ddot, (l_plus - 2 * l_0 + l_minus) / h**2, atol=2e-6)
        np.testing.assert_allclose(l_dot, J @ np.r_[v, w], atol=1e-14)
        np.testing.assert_allclose(l_ddot, J @ np.r_[a, w_dot] + Jdot @ np.r_[v, w], atol=1e-13)


def test_cartesian_jacobian_rpy_matches_differences_of_ik_in_pose6(poses):
    h = 1e-6
    for pose6 in poses[:20]:
        fd = np.empty((6, 6))
        for k in range(6):
            e = np.eye(6)[k] * h
            fd[:, k] = (
                kin.inverse_kinematics(G, *kin.pose_to_matrix(pose6 + e))
                - kin.inverse_kinematics(G, *kin.pose_to_matrix(pose6 - e))
            ) / (2 * h)
        np.testing.assert_allclose(kin.cartesian_jacobian_rpy(G, pose6), fd, atol=2e-9, rtol=0)


# -- singularity measure -------------------------------------------------------------------------
def test_singularity_measure_is_scaled_inverse_condition_and_dimensionless(poses):
    for pose6 in poses[:10]:
        p, R = kin.pose_to_matrix(pose6)
        Js = kin.jacobian(G, p, R) @ np.diag([1, 1, 1, *[1 / G.platform_radius] * 3])
        assert kin.singularity_measure(G, p, R) == pytest.approx(1 / np.linalg.cond(Js), rel=1e-12)
    # a platform twice as large in every length has the same measure at the matching pose
    big = StewartGeometry(base_radius=1.0, platform_radius=0.6, nominal_height=1.3, stroke=0.4)
    for pose6 in poses[:10]:
        scaled = np.r_[2.0 * pose6[:3], pose6[3:]]
        assert kin.singularity_measure(big, *kin.pose_to_matrix(scaled)) == pytest.approx(
            kin.singularity_measure(G, *kin.pose_to_matrix(pose6)), rel=1e-12
        )


def test_twist_of_90_deg_about_z_is_singular():
    """The classic 6-UPS singularity: turned 90 deg about Z, J has a null twist (rotation about
    Z plus heave cannot be resisted) and the measure drops to round-off."""
    p, R = kin.pose_to_matrix([*G.home_position, 0.0, 0.0, math.pi / 2])
    assert kin.singularity_measure(G, p, R) < 1e-12
    assert kin.singularity_measure(G, G.home_position, np.eye(3)) > 0.2
    assert math.isnan(kin.singularity_measure(G, [math.nan, 0, 0], np.eye(3)))
