"""StewartPlant.step_in_contact (robot/contact_step.py's fused kernel) equals evaluating the
contact at the state the step starts from, adding its wrench to the injected one and calling
StewartPlant.step: the same states to the bit, the same ContactResult, the same refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot.contact import ContactModel
from robot.errors import RobotError
from robot.nominal import NominalModel
from robot.plant import StewartPlant
from robot.segments import rotation_zyx

DEG = math.radians(1.0)


def _plants_in_contact(depth, offset, tilt, v_origin):
    """Two identical plants and a fixed face that the movable face meets at ``depth`` [m] of
    pin insertion, lateral ``offset`` (x, z) [m] and ``tilt`` (rx, ry, rz) [rad]."""
    plants = [StewartPlant() for _ in range(2)]
    for plant in plants:
        plant.reset(plant.geometry.home_position, np.eye(3), v_origin=v_origin, w=[0.01, 0.0, 0.02])
    contact = ContactModel()
    p_face, R_face = plants[0].face_pose()
    R_fixed = np.ascontiguousarray(R_face @ rotation_zyx(*tilt).T)
    rel = np.array([offset[0], depth - contact.geometry.pin_protrusion, offset[1]])
    p_fixed = np.ascontiguousarray(p_face - R_fixed @ rel)
    return plants, contact, p_fixed, R_fixed


@pytest.mark.parametrize(
    "depth, offset, tilt",
    [
        (-20e-3, (0.5e-3, 0.2e-3), (0.1 * DEG, 0.0, 0.0)),  # approach
        (5e-3, (3e-3, 0.0), (0.2 * DEG, -0.3 * DEG, 0.1 * DEG)),  # on the chamfers
        (15e-3, (0.02e-3, 0.01e-3), (0.1 * DEG, 0.05 * DEG, 0.0)),  # deep, tilted
    ],
)
def test_fused_step_equals_contact_then_step(depth, offset, tilt):
    plants, contact, p_fixed, R_fixed = _plants_in_contact(depth, offset, tilt, [0.0, 0.02, 0.0])
    fused, split = plants
    nominal = NominalModel(fused.geometry)
    rng = np.random.default_rng(7)
    touched = 0
    for k in range(300):
        dyn = nominal.leg_dynamics(*split.platform_pose())
        u = dyn.gravity_forces + rng.normal(scale=30.0, size=6)
        injected = rng.normal(scale=5.0, size=6) if k % 3 else np.zeros(6)
        ref = contact.evaluate(*split.face_pose(), *split.face_twist(), p_fixed, R_fixed)
        split.step(u, ref.wrench + injected)
        got = fused.step_in_contact(u, injected, contact, p_fixed, R_fixed)
        for name in ref._fields:
            np.testing.assert_array_equal(getattr(got, name), getattr(ref, name), err_msg=name)
        a, b = fused.snapshot(), split.snapshot()
        for name in a._fields:
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        touched += ref.in_contact
    np.testing.assert_array_equal(fused.face_pose()[0], split.face_pose()[0])
    assert (touched > 0) == (depth > 0.0)


def test_fused_step_refuses_bad_input_and_changes_nothing():
    plants, contact, p_fixed, R_fixed = _plants_in_contact(2e-3, (1e-3, 0.0), (0.0,) * 3, None)
    plant = plants[0]
    before = plant.snapshot()
    bad = [
        (np.full(6, np.nan), np.zeros(6)),
        (np.zeros(6), np.array([0.0, np.inf, 0.0, 0.0, 0.0, 0.0])),
        (np.zeros(5), np.zeros(6)),
        (np.zeros(6), np.zeros(3)),
        ("abc", np.zeros(6)),
    ]
    for u, injected in bad:
        with pytest.raises(RobotError):
            plant.step_in_contact(u, injected, contact, p_fixed, R_fixed)
        assert plant.snapshot() is before
    plant.step_in_contact(np.zeros(6), np.zeros(6), contact, p_fixed, R_fixed)
    assert plant.snapshot().step_count == 1
