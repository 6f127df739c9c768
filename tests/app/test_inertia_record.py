"""The tick record carries the plant's own leg-space inertia diagonal beside ARSMC's
estimate (robot.nominal.NominalModel given the plant's true payload)."""

import numpy as np
import pytest

from app.experiments.tracking import inertia_at_bound_pct
from app.upper.loop import DockingLoop, LoopConfig
from app.upper.messages import Command
from control.arsmc import ArsmcParams
from robot.geometry import StewartGeometry
from robot.nominal import NominalModel
from robot.plant_params import TruePlantParams

G = StewartGeometry()


def test_true_inertia_equals_the_nominal_one_when_the_payload_is_nominal():
    exact = TruePlantParams(payload_mass_factor=1.0, payload_com_offset=(0.0, 0.0, 0.0))
    loop = DockingLoop(LoopConfig(scenario="tracking"), plant_params=exact)
    loop.submit(Command.make("run"))
    for _ in range(3):
        loop.tick()
    nominal = NominalModel(G).leg_dynamics(*loop.plant.platform_pose()).inertia
    np.testing.assert_allclose(loop.record.inertia_true, np.diag(nominal), rtol=1e-9)


def test_true_inertia_is_affine_in_the_payload_mass():
    """The payload's spatial inertia scales with its mass (same cuboid, same centre of mass),
    and S^T M S is linear in M: the diagonal at +50 % is the nominal one plus twice the +25 %
    increment, and heavier than nominal on every leg."""
    p, R = G.home_position + np.array([0.002, -0.001, 0.003]), np.eye(3)
    diag = {}
    for f in (1.0, 1.25, 1.5):
        payload = TruePlantParams(payload_mass_factor=f, payload_com_offset=(0, 0, 0)).payload(G)
        diag[f] = np.diag(NominalModel(G, payload=payload).leg_dynamics(p, R).inertia)
    np.testing.assert_allclose(diag[1.5] - diag[1.0], 2.0 * (diag[1.25] - diag[1.0]), rtol=1e-9)
    assert np.all(diag[1.5] > diag[1.25]) and np.all(diag[1.25] > diag[1.0])


def test_at_bound_share_counts_leg_ticks_at_either_bound():
    p = ArsmcParams()
    m = np.full((4, 6), 10.0)
    m[0, :] = p.m_min
    m[1, 0] = p.m_max
    assert inertia_at_bound_pct(m, p) == pytest.approx(100.0 * 7 / 24)
