"""The per-tick fast paths give the results of the checked, uncached computations."""

from __future__ import annotations

import numpy as np
import pytest

from robot.contact import ContactModel
from robot.errors import RobotError
from robot.geometry import StewartGeometry
from robot.kinematics import (
    cross3,
    inverse_kinematics,
    inverse_kinematics_with_jacobian,
    jacobian,
    leg_vectors,
    pose_to_matrix,
    so3_exp,
)
from robot.nominal import NominalModel
from robot.plant import StewartPlant
from robot.plant_params import PayloadSpec
from robot.reachability import check_pose
from robot.segments import rotation_zyx
from robot.sensor import load_wrench_in_sensor

GEOMETRY = StewartGeometry()
RNG_SEED = 7


def test_cross3_is_the_cross_product():
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(50):
        a, b = rng.normal(size=3), rng.normal(size=3)
        np.testing.assert_allclose(cross3(a, b), np.cross(a, b), rtol=0, atol=1e-15)
        np.testing.assert_allclose(cross3(a, b), -cross3(b, a), rtol=0, atol=0)
        assert abs(cross3(a, b) @ a) < 1e-14
    with pytest.raises(RobotError):
        cross3(np.zeros(2), np.zeros(3))


@pytest.mark.parametrize(
    "relative",  # movable face relative to the fixed face: x, y, z [m], rx, ry, rz [rad]
    [
        (3e-3, -0.05, -3e-3, 0.004, -0.003, 0.002),  # approach
        (3e-3, -0.024, -2e-3, 0.004, -0.003, 0.002),  # tips on the lead-in chamfers
        (0.05e-3, -0.01, 0.0, 0.003, 0.0, 0.002),  # pins on the hole walls
        (0.0, 1e-4, 0.0, 0.0005, 0.0, 0.0),  # faces seated
    ],
)
def test_unchecked_contact_is_the_checked_one(relative):
    model = ContactModel()
    p_fixed, R_fixed = np.array([0.0, 1.2, 0.9]), rotation_zyx(0.001, -0.002, 0.003)
    p = p_fixed + R_fixed @ np.array(relative[:3])
    R = R_fixed @ rotation_zyx(*relative[3:])
    v, w = np.array([1e-3, 5e-3, -1e-3]), np.array([1e-3, 0.0, 2e-3])
    checked = model.evaluate(p, R, v, w, p_fixed, R_fixed)
    fast = model.evaluate(p, R, v, w, p_fixed, R_fixed, check=False)
    for name, value in checked._asdict().items():
        np.testing.assert_array_equal(getattr(fast, name), value, err_msg=name)
    np.testing.assert_array_equal(fast.wrench, checked.wrench)


def test_checked_contact_still_refuses_bad_input():
    model = ContactModel()
    z, eye = np.zeros(3), np.eye(3)
    with pytest.raises(RobotError):
        model.evaluate(np.array([np.nan, 0.0, 0.0]), eye, z, z, z, eye)
    with pytest.raises(RobotError):
        model.evaluate(z, 1.1 * eye, z, z, z, eye)


def test_kinematics_cache_is_keyed_by_value_and_hands_out_copies():
    p, R = pose_to_matrix(np.array([0.01, -0.02, 0.66, 0.03, -0.02, 0.05]))
    lengths, J = inverse_kinematics_with_jacobian(GEOMETRY, p, R)
    # mutating what the caller got back changes nothing cached
    lengths[:] = 0.0
    J[:] = 0.0
    leg_vectors(GEOMETRY, p, R)[:] = 0.0
    again, J_again = inverse_kinematics_with_jacobian(GEOMETRY, p, R)
    s = R @ GEOMETRY.platform_points.T + p[:, None] - GEOMETRY.base_points.T
    np.testing.assert_allclose(again, np.linalg.norm(s, axis=0), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(J_again, jacobian(GEOMETRY, p, R))
    # mutating the input in place is a new pose, not a cache hit
    p_moved = p.copy()
    before = inverse_kinematics(GEOMETRY, p_moved, R)
    p_moved[2] += 0.01
    after = inverse_kinematics(GEOMETRY, p_moved, R)
    np.testing.assert_allclose(after, inverse_kinematics(GEOMETRY, p_moved.copy(), R), atol=0)
    assert np.all(np.abs(after - before) > 1e-3)


def test_reachability_cache_applies_each_margin():
    p, R = pose_to_matrix(np.array([0.0, 0.0, 0.65 + 0.095, 0.0, 0.0, 0.0]))
    loose = check_pose(GEOMETRY, p, R)
    tight = check_pose(GEOMETRY, p, R, margin=0.2)
    assert loose.reachable and not tight.reachable
    np.testing.assert_array_equal(loose.stroke_usage, tight.stroke_usage)
    assert check_pose(GEOMETRY, p, R).reachable  # and back: the cache holds no margin
    with pytest.raises(ValueError):
        loose.stroke_usage[0] = 1.0  # result arrays are read-only


def test_plant_frames_follow_the_state():
    plant = StewartPlant(GEOMETRY)
    nominal = NominalModel(GEOMETRY)
    start = plant.snapshot()
    p0, R0 = plant.face_pose()
    f = nominal.gravity_leg_forces(*plant.platform_pose()) + 40.0
    for _ in range(30):
        plant.step(f)
    p1, _ = plant.face_pose()
    # the face twist is the rate of the face pose: semi-implicit Euler moves the pose by the
    # new velocity, so one step's difference is the twist after the step (to O(dt))
    plant.step(f)
    p2, _ = plant.face_pose()
    v2, _ = plant.face_twist()
    np.testing.assert_allclose((p2 - p1) / plant.dt, v2, atol=1e-3 * np.abs(v2).max())
    # platform origin velocity + w x (face offset) is the face velocity
    v_o, w_o = plant.platform_twist()
    p_o, _ = plant.platform_pose()
    v_face, _ = plant.face_twist()
    np.testing.assert_allclose(v_face, v_o + np.cross(w_o, p2 - p_o), atol=1e-12)
    with pytest.raises(ValueError):
        p2[0] = 0.0  # cached arrays are read-only
    plant.restore(start)
    np.testing.assert_array_equal(plant.face_pose()[0], p0)
    np.testing.assert_array_equal(plant.face_pose()[1], R0)
    assert not np.any(plant.face_twist()[0])


def _reference_load_wrench(motion) -> np.ndarray:
    """Newton-Euler on the load in world axes (the formula of robot/sensor.py), then sensor axes."""
    pay, R = motion.payload, motion.R_world_sensor
    m, o = pay.mass, motion.sensor_position
    f_c, t_c = motion.face_wrench_world[:3], motion.face_wrench_world[3:]
    w, dw = motion.angular_velocity, motion.angular_acceleration
    inertia = R @ pay.inertia_matrix @ R.T
    g_minus_a = m * (motion.gravity - motion.com_acceleration)
    force = g_minus_a + f_c
    torque = (
        np.cross(motion.com_position - o, g_minus_a)
        + t_c
        + np.cross(motion.face_position - o, f_c)
        - (inertia @ dw + np.cross(w, inertia @ w))
    )
    return np.concatenate([R.T @ force, R.T @ torque])


def test_load_wrench_in_sensor_matches_world_axes_newton_euler():
    from robot.plant import LoadMotion

    rng = np.random.default_rng(RNG_SEED)
    for _ in range(30):
        R = so3_exp(rng.normal(scale=0.5, size=3))
        o = rng.normal(scale=0.5, size=3)
        motion = LoadMotion(
            R_world_sensor=R,
            sensor_position=o,
            face_position=o + rng.normal(scale=0.3, size=3),
            com_position=o + rng.normal(scale=0.3, size=3),
            com_acceleration=rng.normal(size=3),
            angular_velocity=rng.normal(size=3),
            angular_acceleration=rng.normal(size=3),
            gravity=np.array([0.0, 0.0, -9.81]),
            face_wrench_world=rng.normal(scale=20.0, size=6),
            payload=PayloadSpec(52.68, tuple(rng.normal(scale=0.1, size=3)), (1.2, 2.3, 1.7)),
        )
        np.testing.assert_allclose(
            load_wrench_in_sensor(motion), _reference_load_wrench(motion), rtol=0, atol=1e-11
        )
