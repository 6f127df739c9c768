"""The adaptation ablation's exciting trajectory: leg-space steps that are what they claim."""

import numpy as np

from app.experiments.adaptation import exciting_scenario, face_jacobian
from app.upper.reference import leg_reference
from app.upper.world import DockingCell
from robot.geometry import StewartGeometry

G = StewartGeometry()
CELL = DockingCell(geometry=G)
Z6 = np.zeros(6)


def _lengths(face):
    return leg_reference(G, face, Z6, Z6, Z6, Z6, Z6).lengths


def test_face_jacobian_predicts_small_leg_changes():
    home = CELL.home_face_pose
    J = face_jacobian(G, home)
    d = np.array([1e-3, -2e-3, 1.5e-3, 0.004, -0.003, 0.002])
    np.testing.assert_allclose(_lengths(home + d) - _lengths(home), J @ d, atol=2e-5)


def test_exciting_trajectory_steps_each_leg_independently_and_returns_home():
    sc = exciting_scenario(CELL, G, seed=3)
    home = _lengths(CELL.home_face_pose)
    legs = np.array([_lengths(w) - home for w in sc.plan.waypoints])
    steps = np.diff(legs, axis=0)
    assert np.all(np.abs(legs) <= 4e-3 + 1e-4)  # within 2 leg_step of home (linearised)
    np.testing.assert_allclose(legs[-1], 0.0, atol=1e-12)
    assert np.all(np.abs(steps[:-1]).max(axis=0) > 1.5e-3)  # every leg moves, by mm
    rho = np.corrcoef(steps[:-1].T)[np.triu_indices(6, 1)]
    assert np.abs(rho).max() < 0.45  # independent draws over 39 steps: sample correlations
    assert sc.mask == (False,) * 6 and sc.duration == sc.plan.duration + 0.5
