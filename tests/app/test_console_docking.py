"""The docking read-out and the camera presets (app/console/docking_view.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from app.console.docking_view import camera_preset, docking_markdown, misalignment
from app.upper.messages import Snapshot
from robot.kinematics import matrix_to_pose


def test_misalignment_is_measured_in_the_fixed_faces_frame():
    R_fix = Rotation.from_euler("z", 30, degrees=True).as_matrix()
    p_fix = np.array([0.1, 0.8, 0.9])
    # 12 mm short along the fixed face's y, 3 mm and 4 mm across it, tilted 2 deg about x
    d = np.array([0.003, -0.012, 0.004])
    R = R_fix @ Rotation.from_euler("x", 2.0, degrees=True).as_matrix()
    face = matrix_to_pose(p_fix + R_fix @ d, R)
    gap, lateral, angle = misalignment(face, p_fix, R_fix)
    assert gap == pytest.approx(0.012) and lateral == pytest.approx(0.005)
    assert math.degrees(angle) == pytest.approx(2.0)


def test_readout_names_depth_misalignment_force_against_the_limit_and_phase():
    snap = Snapshot(
        face_pose=(0.0, -0.002, 0.0, 0.0, 0.0, 0.0),
        pin_depths=(0.004, 0.0125, 0.0, 0.0, 0.0, 0.0),
        contact_force_max=250.0,
        docking_phase="rigid_collision",
    )
    text = docking_markdown(snap, np.zeros(3), np.eye(3))
    for part in ("rigid_collision", "insertion depth 12.5 mm", "gap 2.0 mm", "lateral 0.00 mm",
                 "250.0 N of 200 N (125 %) **OVER**"):  # fmt: skip
        assert part in text, part


def test_camera_presets_look_at_the_interface_or_the_face():
    face, fixed = np.array([0.0, 0.7, 0.9]), np.array([0.0, 0.8, 0.9])
    pos, look = camera_preset("interface", face, fixed)
    assert look == pytest.approx((0.0, 0.75, 0.9))
    assert 0.3 < np.linalg.norm(np.subtract(pos, look)) < 0.8  # a close-up, not the overview
    assert camera_preset("follow", face, fixed)[1] == pytest.approx(tuple(face))
    assert camera_preset("follow", np.full(3, np.nan), fixed) == camera_preset("overview", 0, 0)
    with pytest.raises(ValueError):
        camera_preset("top", face, fixed)
