"""Scene maths: the one quaternion conversion, leg frames from IK, stroke colours, paths."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from app.console.scene import (
    PathBuffer,
    leg_frames,
    quat_xyzw_to_wxyz,
    robot_visuals,
    rotation_wxyz,
    stroke_colors,
    wxyz_to_matrix,
    z_to_direction_wxyz,
)
from robot.geometry import StewartGeometry
from robot.kinematics import inverse_kinematics
from robot.urdf import ASSETS_DIR, URDF_NAME


def test_xyzw_to_wxyz_moves_the_scalar_first():
    q = quat_xyzw_to_wxyz([0.1, 0.2, 0.3, 0.9])
    np.testing.assert_array_equal(q, [0.9, 0.1, 0.2, 0.3])
    stack = quat_xyzw_to_wxyz(np.array([[0, 0, 0, 1.0], [1.0, 0, 0, 0]]))
    np.testing.assert_array_equal(stack, [[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
    with pytest.raises(ValueError):
        quat_xyzw_to_wxyz([1.0, 0.0, 0.0])


def test_wxyz_round_trip_against_scipy():
    rng = np.random.default_rng(3)
    for R in Rotation.random(20, random_state=rng).as_matrix():
        q = rotation_wxyz(R)
        np.testing.assert_allclose(wxyz_to_matrix(q), R, atol=1e-12)
    # a 90 deg turn about +Z in viser order: (cos 45, 0, 0, sin 45)
    Rz = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    np.testing.assert_allclose(np.abs(rotation_wxyz(Rz)), [2**-0.5, 0, 0, 2**-0.5], atol=1e-12)


def test_leg_quaternions_turn_z_onto_each_leg():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(50, 3))
    d[:, 2] = np.abs(d[:, 2]) + 0.1
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    for q, di in zip(z_to_direction_wxyz(d), d, strict=True):
        np.testing.assert_allclose(wxyz_to_matrix(q) @ [0, 0, 1.0], di, atol=1e-12)
        assert abs(np.linalg.norm(q) - 1.0) < 1e-12


def test_stroke_colour_map_green_yellow_red_and_symmetric():
    c = stroke_colors([0.0, 0.5, 1.0, -1.0, 2.0, np.nan])
    np.testing.assert_array_equal(c[0], [40, 170, 70])
    np.testing.assert_array_equal(c[1], [230, 200, 40])
    np.testing.assert_array_equal(c[2], [215, 40, 35])
    np.testing.assert_array_equal(c[3], c[2])  # -1 as +1
    np.testing.assert_array_equal(c[4], c[2])  # clipped
    np.testing.assert_array_equal(c[5], [128, 128, 128])
    # red rises and green falls monotonically with |usage|
    u = np.linspace(0.0, 1.0, 41)
    rgb = stroke_colors(u).astype(int)
    assert np.all(np.diff(rgb[:, 1][u >= 0.5]) <= 0) and np.all(np.diff(rgb[:, 0][u <= 0.5]) >= 0)


def test_leg_frames_match_inverse_kinematics():
    """Cylinder at the base joint, rod at the platform joint, z along the leg, length = IK."""
    g = StewartGeometry()
    R = Rotation.from_euler("xyz", [0.02, -0.03, 0.05]).as_matrix()
    p = g.home_position + np.array([0.01, -0.02, 0.03])
    base, tips, quats = leg_frames(g, p, rotation_wxyz(R))
    np.testing.assert_allclose(base, g.base_points)
    np.testing.assert_allclose(tips, (R @ g.platform_points.T).T + p, atol=1e-12)
    lengths = np.linalg.norm(tips - base, axis=1)
    np.testing.assert_allclose(lengths, inverse_kinematics(g, p, R), atol=1e-12)
    for q, a, b in zip(quats, base, tips, strict=True):
        np.testing.assert_allclose(wxyz_to_matrix(q) @ [0, 0, 1.0], (b - a) / np.linalg.norm(b - a))


def test_urdf_visuals_are_grouped_by_what_moves_them():
    parts = robot_visuals(ASSETS_DIR / URDF_NAME)
    groups = {(p.group, p.leg) for p in parts}
    assert {("cylinder", i) for i in range(6)} <= groups and {
        ("rod", i) for i in range(6)
    } <= groups
    assert all(p.mesh_file.exists() for p in parts)
    g = StewartGeometry()
    seg = [p for p in parts if p.mesh_file.name == "movable_segment.stl"]
    assert len(seg) == 1 and seg[0].group == "platform"
    np.testing.assert_allclose(seg[0].position, g.face_in_platform, atol=1e-9)
    balls = [p for p in parts if p.group == "world" and p.mesh_file.name == "joint_ball.stl"]
    np.testing.assert_allclose(
        sorted(map(tuple, (b.position for b in balls))),
        sorted(map(tuple, g.base_points)),
        atol=1e-9,
    )


def test_path_buffer_is_bounded_and_keeps_order():
    path = PathBuffer(capacity=4, min_step=1e-3)
    assert path.segments().shape == (3, 2, 3)
    for k in range(6):
        assert path.append([k * 0.01, 0, 0])
    assert not path.append([0.05 + 1e-4, 0, 0])  # below min_step
    assert not path.append([np.nan, 0, 0])
    np.testing.assert_allclose(path.ordered()[:, 0], [0.02, 0.03, 0.04, 0.05])
    seg = path.segments()
    np.testing.assert_allclose(seg[:, 0, 0], [0.02, 0.03, 0.04])
    np.testing.assert_allclose(seg[:, 1, 0], [0.03, 0.04, 0.05])
    short = PathBuffer(capacity=5)
    short.append([1.0, 2.0, 3.0])
    short.append([1.0, 2.0, 3.1])
    s = short.segments()
    assert s.shape == (4, 2, 3) and np.allclose(s[1:, 0], s[1:, 1])  # padding has zero length
