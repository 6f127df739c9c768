"""The generated URDF: checked-in copy in sync, loads in Pinocchio and yourdfpy, frames and mass
where the geometry says."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy

from robot.geometry import StewartGeometry
from robot.urdf import ASSETS_DIR, generated_files, leg_frame_rotations, urdf_path

G = StewartGeometry()


@pytest.fixture(scope="module")
def model() -> pin.Model:
    return pin.buildModelFromUrdf(str(urdf_path()))


def _frames_at(model: pin.Model, q: np.ndarray) -> pin.Data:
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    return data


def _placement(model, data, name: str) -> pin.SE3:
    assert model.existFrame(name), name
    return data.oMf[model.getFrameId(name)]


def test_checked_in_assets_match_a_fresh_generation():
    files = generated_files(StewartGeometry())
    assert "stewart.urdf" in files and len(files) > 1
    for rel, data in files.items():
        path = ASSETS_DIR / rel
        assert path.is_file(), f"{rel} missing: run `stewart-dock assets` to regenerate"
        assert path.read_bytes() == data, f"{rel} is stale: run `stewart-dock assets` to regenerate"


def test_generation_is_deterministic():
    assert generated_files(StewartGeometry()) == generated_files(StewartGeometry())


def test_pinocchio_loads_the_tree(model):
    names = list(model.names)
    for i in range(6):
        for joint in ("u1", "u2", "prismatic"):
            assert f"leg{i}_{joint}" in names
    assert "platform_joint" in names
    # 6 x (2 revolute + 1 prismatic) + free flyer (7 coordinates, 6 velocities)
    assert (model.nq, model.nv) == (18 + 7, 18 + 6)
    free = model.joints[model.getJointId("platform_joint")]
    assert free.shortname() == "JointModelFreeFlyer"


def test_leg_rods_meet_the_platform_joints_at_neutral(model):
    data = _frames_at(model, pin.neutral(model))
    for i in range(6):
        rod = _placement(model, data, f"leg{i}_rod")
        np.testing.assert_allclose(rod.translation, G.platform_points_home[i], atol=1e-12, rtol=0)
        # and the leg frame's z axis runs along the home leg direction
        cylinder = _placement(model, data, f"leg{i}_cylinder")
        np.testing.assert_allclose(cylinder.translation, G.base_points[i], atol=1e-12, rtol=0)
        np.testing.assert_allclose(cylinder.rotation[:, 2], G.home_leg_directions[i], atol=1e-12)
        np.testing.assert_allclose(cylinder.rotation, leg_frame_rotations(G)[i], atol=1e-12)


def test_prismatic_coordinate_is_leg_extension(model):
    """q_prismatic = l - l0 [m]: the rod frame slides along the leg by exactly that much."""
    q = pin.neutral(model)
    for i in range(6):
        q[model.joints[model.getJointId(f"leg{i}_prismatic")].idx_q] = 0.03 * (i - 2.5)
    data = _frames_at(model, q)
    for i in range(6):
        rod = _placement(model, data, f"leg{i}_rod").translation
        expected = G.platform_points_home[i] + 0.03 * (i - 2.5) * G.home_leg_directions[i]
        np.testing.assert_allclose(rod, expected, atol=1e-12, rtol=0)
        assert np.linalg.norm(rod - G.base_points[i]) == pytest.approx(
            G.home_leg_lengths[i] + 0.03 * (i - 2.5), abs=1e-12
        )


def test_platform_frames_where_the_geometry_says(model):
    data = _frames_at(model, pin.neutral(model))
    home = G.home_position
    expected = {
        "platform": home,
        "sensor": home + G.sensor_in_platform,
        "payload": home + G.payload_com_in_platform,
        "end_face": home + G.face_in_platform,
    }
    for name, position in expected.items():
        placement = _placement(model, data, name)
        np.testing.assert_allclose(placement.translation, position, atol=1e-12, rtol=0)
        np.testing.assert_allclose(placement.rotation, np.eye(3), atol=1e-12)
    # the frames ride on the free flyer: a platform pose moves them rigidly
    q = pin.neutral(model)
    pose = pin.SE3(pin.rpy.rpyToMatrix(0.05, -0.03, 0.2), np.array([0.01, 0.02, -0.01]))
    idx = model.joints[model.getJointId("platform_joint")].idx_q
    q[idx : idx + 7] = pin.SE3ToXYZQUAT(pose)
    moved = _frames_at(model, q)
    T_world_platform = pin.SE3(np.eye(3), home) * pose  # free flyer after the joint origin
    np.testing.assert_allclose(
        _placement(model, moved, "end_face").translation,
        T_world_platform.act(G.face_in_platform),
        atol=1e-12,
    )


def test_moving_mass_and_payload_inertia(model):
    moving = sum(model.inertias[j].mass for j in range(1, model.njoints))
    expected = 6 * (G.cross_mass + G.cylinder_mass + G.rod_mass) + G.plate_mass + G.payload_mass
    assert moving == pytest.approx(expected, abs=1e-9)
    platform = model.inertias[model.getJointId("platform_joint")]
    assert platform.mass == pytest.approx(G.plate_mass + G.payload_mass, abs=1e-12)
    # the payload's inertia about its own centre, recovered from the lumped platform body
    plate = pin.Inertia(
        G.plate_mass,
        np.array([0.0, 0.0, 0.5 * G.plate_thickness]),
        np.diag(
            [
                G.plate_mass * (3 * G.plate_radius**2 + G.plate_thickness**2) / 12,
                G.plate_mass * (3 * G.plate_radius**2 + G.plate_thickness**2) / 12,
                0.5 * G.plate_mass * G.plate_radius**2,
            ]
        ),
    )
    payload = pin.Inertia(G.payload_mass, G.payload_com_in_platform, np.diag(G.payload_inertia))
    np.testing.assert_allclose((plate + payload).matrix(), platform.matrix(), atol=1e-9)


def test_yourdfpy_loads_with_meshes():
    robot = yourdfpy.URDF.load(str(urdf_path()))
    assert {f"leg{i}_rod" for i in range(6)} <= set(robot.link_map)
    legs = {f"leg{i}_{j}" for i in range(6) for j in ("u1", "u2", "prismatic")}
    assert legs <= set(robot.actuated_joint_names)
    assert len(robot.scene.geometry) >= 8  # every visual mesh loaded from assets/meshes
    for i in range(6):
        T = robot.get_transform(f"leg{i}_rod", "base_link")
        np.testing.assert_allclose(T[:3, 3], G.platform_points_home[i], atol=1e-9)
    T = robot.get_transform("end_face", "base_link")
    np.testing.assert_allclose(T[:3, 3], G.home_position + G.face_in_platform, atol=1e-9)
